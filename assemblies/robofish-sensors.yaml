# The prototype with its instruments (paper, section IV.A): a 50 Hz IMU, a pressure sensor (eq. 25),
# the overhead tracking camera over the 400 cm x 200 cm tank and the Kalman filter on its track.
# Open loop: the CPG commands are still system inputs.  The closed-loop variants extend this file.
# The tank is centred on the inertial origin (camera.tank_min/max); the fish starts 1.5 m from its
# -X wall at 0.2 m depth so a forward swim stays in view.
name: robofish-sensors
extends: robofish.yaml
description: Prototype with IMU, pressure sensor, overhead camera and Kalman track filter

blocks:
  imu:
    type: IMU
    structure: {rate: 50, offset: 0}
    params:
      attitude_std: [1 deg, 1 deg, 2 deg]        # the paper's stated accuracy
      rate_std: [0.5 deg/s, 0.5 deg/s, 0.5 deg/s]
      accel_std: [0.02 m/s^2, 0.02 m/s^2, 0.02 m/s^2]
      mass: = body.mass                          # bound: follows the body (the IMU derives V' from F)
  pressure:
    type: PressureSensor
    structure: {rate: 50, offset: 0}
    params: {rho: 1000 kg/m^3, g: 9.8 m/s^2, p_atm: 101325 Pa, std: 20 Pa}
  camera:
    type: OverheadCamera
    structure: {rate: 25, offset: 0}
    params: {std: 0.01 m, tank_min: [-2 m, -1 m], tank_max: [2 m, 1 m]}
  kalman:                                        # declared after the camera: filters each frame at once
    type: TrackKalman
    structure: {rate: 25, offset: 0}
    params: {meas_std: 0.01 m, accel_std: 0.02 m/s^2, v0_std: 0.1 m/s}

connections:
  imu.q: body.q
  imu.omega: body.omega
  imu.V: body.V
  imu.F: body.F                                  # an input as a source: the sum that feeds it
  pressure.depth: "body.position[2]"
  camera.xy: "body.position[0:2]"
  kalman.xy: camera.xy
  kalman.visible: camera.visible

initial:
  body.position: [-1.5 m, 0 m, 0.2 m]

outputs:
  imu_roll:   {from: "imu.attitude[0]", unit: deg, description: IMU roll}
  imu_pitch:  {from: "imu.attitude[1]", unit: deg, description: IMU pitch}
  imu_yaw:    {from: "imu.attitude[2]", unit: deg, description: IMU yaw}
  imu_wx:     {from: "imu.rate[0]", unit: deg/s, description: IMU angular rate}
  imu_wy:     {from: "imu.rate[1]", unit: deg/s}
  imu_wz:     {from: "imu.rate[2]", unit: deg/s}
  imu_ax:     {from: "imu.accel[0]", unit: m/s^2, description: IMU specific force (body frame)}
  imu_ay:     {from: "imu.accel[1]", unit: m/s^2}
  imu_az:     {from: "imu.accel[2]", unit: m/s^2}
  pressure:   {from: "pressure.pressure[0]", unit: Pa, description: absolute pressure}
  depth_meas: {from: "pressure.depth[0]", unit: m, description: depth from pressure (eq. 25)}
  cam_X:      {from: "camera.xy[0]", unit: m, description: overhead camera X}
  cam_Y:      {from: "camera.xy[1]", unit: m, description: overhead camera Y}
  cam_visible: {from: "camera.visible[0]", description: 1 while the fish is inside the tank}
  kf_X:       {from: "kalman.xy[0]", unit: m, description: Kalman-filtered X}
  kf_Y:       {from: "kalman.xy[1]", unit: m, description: Kalman-filtered Y}
  kf_VX:      {from: "kalman.v[0]", unit: m/s, description: Kalman-filtered inertial X velocity}
  kf_VY:      {from: "kalman.v[1]", unit: m/s}
