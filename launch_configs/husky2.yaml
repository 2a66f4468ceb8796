# Real Husky A300 "husky2": wheel + GPS/IMU SLAM, no lidar.
id: husky2
clock: system
devices:
  base: "socketcan:can0"
  autopilot: "/dev/ttyACM0:921600"                  # autopilot on USB serial
  detections: "zenoh:fleet/husky2/detections?connect=tcp/127.0.0.1:7447"
slam:
  engine: wheel_gps
  datum: {latitude_deg: 40.0076, longitude_deg: -105.2659, altitude_m: 1624.0}
tracking:
  mode: conservative
  targets: [t1, t2, t4, t5]
zenoh:
  mode: peer
  listen: ["tcp/0.0.0.0:7447"]
  connect: ["tcp/192.168.131.11:7447"]              # husky1 on the team LAN
neighbours:
  - {id: husky1, rule: hs_cf, common_targets: [t1, t2, t5]}
logging: {run_dir: /var/log/fieldstack, record_raw: true}
bridge: {ros2: true, ros2_namespace: /husky2}
# The estimator thread at SCHED_FIFO 10 (field/priority.py): in the emulated fleet with
# a camera's 50 ms detector latency, detection to estimate p99 inside the node was
# 10-20 ms against 17-24 ms at normal scheduling on a quiet 2-core host, and 25-37
# against 97-165 ms on a busy one; seen by a subscriber it is slower (README,
# benchmarks/results/field.md). It needs
# CAP_SYS_NICE, which deploy/systemd/fieldstack@.service gives (AmbientCapabilities);
# without it field run refuses to start, saying so (remove this line to run without).
runtime: {estimator_realtime: 10}
