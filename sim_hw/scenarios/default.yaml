# Default emulated run: two Huskies in a 30 m x 20 m hall with pillars and crates,
# five targets moving by paper eq. 8. Ports 0 = any free port, printed at start.
name: default
seed: 7
duration_s: 120
speed: 1.0

datum: {latitude_deg: 40.0076, longitude_deg: -105.2659, altitude_m: 1624.0}

world:
  physics_dt_s: 0.005
  room: {xmin: -15, ymin: -10, xmax: 15, ymax: 10, height: 4}
  walls:
    - {start: [-15, 4], end: [-9, 4], height: 2.5}     # partition in the west bay
  boxes:
    - {min: [-3, 6, 0], max: [-1, 7.5, 1.2]}          # crates
    - {min: [6, -8, 0], max: [8.5, -6.5, 1.5]}
    - {min: [-11, -7, 0], max: [-9.5, -5, 2.0]}
  cylinders:
    - {center: [0, -5], radius: 0.4, height: 4}       # pillars
    - {center: [-8, 0], radius: 0.3, height: 4}
    - {center: [9, 4], radius: 0.5, height: 4}

robots:
  - id: husky1                                        # lidar SLAM robot
    start: {x: -5, y: 0, yaw: 0}
    devices:
      base: {true_wheel_radius_m: 0.1640, true_track_m: 0.990, slip: 0.02}
      autopilot: {gps: {horizontal_std_m: 0.5, vertical_std_m: 1.0}}
      lidar: {height_m: 0.6, range_std_m: 0.01}
      detector: {rate_hz: 2, range_m: 12, noise_std_m: 0.3}
  - id: husky2                                        # wheel + GPS/IMU robot, no lidar
    start: {x: 5, y: 0, yaw: 3.14159}
    devices:
      base: {true_wheel_radius_m: 0.1615, true_track_m: 0.975, slip: 0.03}
      autopilot: {gps: {horizontal_std_m: 0.8, vertical_std_m: 1.5}}
      detector: {rate_hz: 2, range_m: 12, covariance: [[0.16, 0.02], [0.02, 0.12]]}

# Paper eq. 8 on a 1 s grid. The paper's Q = 0.08 I per step is a velocity random walk
# that carries an open-loop target tens of metres out of this hall within two minutes, so
# the scenario's truth uses a smaller Q; trackers keep the paper's 0.08 (conservative).
target_model: {dt_s: 1.0, process_noise: 0.0001}

targets:                                              # t1, t2, t5 start in both ranges
  - id: t1
    initial: [0, 0.1, 3, 0]
    script:
      - {t: 20, u: [-0.01, 0.005]}
      - {t: 40, u: [0, 0]}
      - {t: 80, u: [0.01, -0.005]}
      - {t: 100, u: [0, 0]}
  - id: t2
    initial: [0, -0.1, -3, 0.1]
    script:
      - {t: 30, u: [0.01, -0.01]}
      - {t: 50, u: [-0.01, 0.01]}
      - {t: 70, u: [0, 0]}
  - id: t3                                            # west: husky1 only
    initial: [-11, 0, 6, -0.05]
  - id: t4                                            # east: husky2 only
    initial: [12, -0.05, -6, 0]
    script:
      - {t: 10, u: [0, 0.01]}
      - {t: 40, u: [0, -0.01]}
      - {t: 70, u: [0, 0]}
  - id: t5
    initial: [1, 0, 0, 0]

gps_outages:
  - {robot: husky1, start_s: 60, end_s: 75}

zenoh: {listen: "tcp/127.0.0.1:0"}
