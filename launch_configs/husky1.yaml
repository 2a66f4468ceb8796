# Real Husky A300 "husky1": lidar-inertial SLAM (VLP-16 + autopilot IMU/GPS + wheels).
id: husky1
clock: system
devices:
  base: "socketcan:can0"                            # Lynx motor controllers, 1 Mbit/s
  autopilot: "udpin:0.0.0.0:14550"                  # autopilot streams MAVLink 2 here
  lidar: "udp://0.0.0.0:2368?position_port=8308"    # VLP-16 factory ports
  detections: "zenoh:fleet/husky1/detections?connect=tcp/127.0.0.1:7447"
slam:
  engine: lidar_inertial
  datum: {latitude_deg: 40.0076, longitude_deg: -105.2659, altitude_m: 1624.0}
tracking:
  mode: conservative
  targets: [t1, t2, t3, t5]
  dt_s: 0.1
  process_noise: 0.08
zenoh:
  mode: peer
  listen: ["tcp/0.0.0.0:7447"]
  connect: ["tcp/192.168.131.12:7447"]              # husky2 on the team LAN
neighbours:
  - {id: husky2, rule: hs_cf, common_targets: [t1, t2, t5]}
fusion: {period_s: 0.5, ack_timeout_s: 0.5, cf_timeout_s: 2.0}
logging: {run_dir: /var/log/fieldstack, record_raw: true}
bridge: {ros2: true, ros2_namespace: /husky1}
# The estimator thread at SCHED_FIFO 10, Zenoh's threads at 11, above it, so a
# detection is received while the estimator works, and the node's other threads at 9,
# so that none holding the GIL is starved by normal work (field/priority.py). In the emulated
# fleet with a camera's 50 ms detector latency, on a busy 2-core host, detection to
# estimate p99 inside the node was 17 / 21 ms (lidar / wheel-GPS robot) with all
# three, 32 / 23 without node_realtime, 56 / 29 with the estimator's alone and 77 / 65
# at normal scheduling; seen by a subscriber 44 / 42, 75 / 62, 84 / 72 and 81 / 78
# (README, benchmarks/results/field.md). It
# needs CAP_SYS_NICE, which deploy/systemd/fieldstack@.service gives
# (AmbientCapabilities); without it field run refuses to start, saying so (remove
# this line to run without).
runtime: {estimator_realtime: 10, zenoh_realtime: 11, node_realtime: 9}
