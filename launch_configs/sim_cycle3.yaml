# Three robots whose links form a cycle: channel filters would double count on it,
# so every link fuses by covariance intersection (HS-CI).
scenario: default
robots:
  - id: husky1
    clock: sim
    devices: {base: auto, autopilot: auto, lidar: auto, detections: auto}
    slam: {engine: lidar_inertial}
    tracking: {mode: hs_ci, targets: [t1, t2, t3, t5]}
    neighbours: [{id: husky2, rule: hs_ci}, {id: husky3, rule: hs_ci}]
  - id: husky2
    clock: sim
    devices: {base: auto, autopilot: auto, detections: auto}
    slam: {engine: wheel_gps}
    tracking: {mode: hs_ci, targets: [t1, t2, t4, t5]}
    neighbours: [{id: husky1, rule: hs_ci}, {id: husky3, rule: hs_ci}]
  - id: husky3
    clock: sim
    devices: {base: auto, autopilot: auto, detections: auto}
    slam: {engine: wheel_gps}
    tracking: {mode: hs_ci, targets: [t1, t5]}
    neighbours: [{id: husky1, rule: hs_ci}, {id: husky2, rule: hs_ci}]
