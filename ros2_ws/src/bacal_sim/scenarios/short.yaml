# Virtual-stand scenario for tests and CI: the default block and stand, a quick operator and a
# short plan. Every key is required except torsion, faults and plan.
format: bacal-scenario/1            # file format id
name: short                         # scenario name, written into the truth file

block:
  parameters:                       # the 24 truths, calibration-file names, reporting units
    b_x: 450.0                      # bias X, ug
    b_y: -320.0                     # bias Y, ug
    b_z: 780.0                      # bias Z, ug
    m_x: 350.0                      # scale-factor error X, ppm
    m_y: -520.0                     # scale-factor error Y, ppm
    m_z: 810.0                      # scale-factor error Z, ppm
    eta_xy: 150.0                   # non-orthogonality X-Y (full angle), arcsec
    eta_xz: -95.0                   # non-orthogonality X-Z, arcsec
    eta_yz: 230.0                   # non-orthogonality Y-Z, arcsec
    k_x: 12.0                       # nonlinearity X, ug/g2
    k_y: -18.0                      # nonlinearity Y, ug/g2
    k_z: 25.0                       # nonlinearity Z, ug/g2
    k_xy: 15.0                      # cross-coupling X by Y, ug/g2
    k_xz: -22.0                     # cross-coupling X by Z, ug/g2
    k_yx: 8.0                       # cross-coupling Y by X, ug/g2
    k_yz: 30.0                      # cross-coupling Y by Z, ug/g2
    k_zx: -12.0                     # cross-coupling Z by X, ug/g2
    k_zy: 40.0                      # cross-coupling Z by Y, ug/g2
    e_x: 300.0                      # mounting error after R_n, about x, arcsec
    e_y: -200.0                     # mounting error after R_n, about y, arcsec
    e_z: 450.0                      # mounting error after R_n, about z, arcsec
    beta_x: 18.0                    # face-2 inter-face error, vertical plane x, arcsec
    beta_y: -12.0                   # face-2 inter-face error, vertical plane y, arcsec
    chi: 6.0                        # table-axis elevation, arcsec
  mounting_nominal_deg: [0.5, -0.8, 2.0]  # R_n = Exp(this rotation vector), deg (large part)

stand:                              # the true stand
  gamma_deg: 45.0                   # face-trace angle to the axis, deg
  delta_arcsec: 25.0                # true inter-face horizontal angle minus 2 gamma, arcsec
  level_arcsec: [0.3, -0.4]         # true levelling errors lambda_1, lambda_2, arcsec
  g_local_mps2: 9.8192              # true local gravity, m/s2

known:                              # what attestation and the level tell the estimator
  delta_arcsec: 25.3                # attested Delta (0.3 arcsec off), arcsec
  level_arcsec: [0.1, -0.2]         # level readings per set-up, arcsec
  g_local_mps2: 9.81921             # surveyed local gravity (1 ppm off), m/s2

noise:                              # block noise and bias stability, per channel x, y, z
  white_ug_rtsec: [10.0, 10.0, 10.0]  # white density N: sigma(T) = N / sqrt(T), ug*sqrt(s)
  flicker_ug: [0.5, 0.5, 0.5]       # flicker floor B of the Allan deviation, ug
  flicker_band_s: [1.0, 100.0]      # averaging times over which the floor is flat, s
  drift_ug_per_h: [0.3, -0.2, 0.4]  # linear bias drift from the start, ug/h
  turn_on_ug: [5.0, 5.0, 5.0]       # turn-on bias repeatability per power-on, ug (1 sigma)

transient:                          # settling after each turn: db(t) = db_ss (1 - exp(-t/tau))
  tau_s: 5.0                        # time constant, s
  delta_b_ss_ug: [3.0, -2.0, 4.0]   # full settling step per channel, ug
  reference_turn_deg: 15.0          # turns this large or larger get the full step, deg

torsion:                            # orientation-dependent torsion bending, docs/method.md §7.2
  enabled: false                    # true: apply eq. 7.1 on top of eq. 2.1
  shape: threshold                  # w(s): quad, quartic or threshold
  b1_ug: [3.0, -3.0, 3.0]           # odd bias change B1 per unit OA load, ug
  b2_ug: [10.0, -10.0, 10.0]        # even bias change B2, ug
  s2_ppm: [10.0, 10.0, -10.0]       # even scale-factor change S2, ppm
  xi_arcsec: [2.0, -2.0, 2.0]       # IA cocking toward OA per g of OA load, arcsec

table:                              # the rotary table (angles are table readings)
  kind: manual                      # manual (operator turns it) or motorised (MOVE/STOP)
  max_rate_deg_s: 10.0              # motor rate limit, deg/s of simulated time
  accel_deg_s2: 5.0                 # motor acceleration, deg/s2
  initial_angle_deg: 0.0            # reading at the start, deg
  e1_arcsec: 0.2                    # periodic error, first harmonic amplitude, arcsec
  alpha1_deg: 30.0                  # periodic error, first harmonic phase, deg
  e2_arcsec: 0.15                   # periodic error, second harmonic amplitude, arcsec
  alpha2_deg: -60.0                 # periodic error, second harmonic phase, deg
  position_noise_arcsec: 0.2        # random reading error per position (1 sigma), arcsec
  reading_noise_arcsec: 0.05        # white noise of each reading (1 sigma), arcsec
  identity: [BACAL-SIM, UM1-C-VIRTUAL, SN0001, '1.0']  # *IDN? fields

accel:                              # block electronics, bacal-frame/1
  rate_hz: 100.0                    # frame rate in device time, Hz
  lsb_mps2: 1.0e-7                  # nominal scale, m/s2 per LSB
  range_mps2: 20.0                  # over-range limit per channel, m/s2
  temperature_c: 45.0               # reported block temperature, degC
  warmup_s: 20.0                    # "temperature not settled" after each power-on, s
  clock_ppm: 20.0                   # device tick rate error against simulated time, ppm

operator:                           # the simulated operator
  mount_s: 5.0                      # start to face 1 mounted and announced, s
  remount_s: 60.0                   # time to re-mount onto the other face, s
  power: kept                       # kept (bias continuous) or cycled (new turn-on bias)
  reaction_s: 1.0                   # delay before acting on a request, s
  turn_rate_deg_s: 15.0             # human turning rate, deg/s
  turn_accel_deg_s2: 15.0           # human turning acceleration, deg/s2
  overshoot_deg: 0.4                # first turn overshoots the target by this, deg
  correction_rate_deg_s: 0.2        # slow correction rate back to the target, deg/s
  pause_s: 1.0                      # pause between the overshoot and the correction, s
  final_error_arcsec: 3.0           # scatter of where the reading is left (1 sigma), arcsec

plan:                               # suggested plan, written into --params-out for the estimator
  name: thesis                      # thesis (each angle once) or time_symmetric
  step_deg: 30.0                     # step between positions, deg
  half_range_deg: 45.0              # half width of the ranges around 0 and 180 deg, deg
  settle_s: 20.0                    # stillness before averaging, s
  dwell_s: 80.0                     # averaging interval, s (80: sigma(k) 3.1 ug/g2, under the 5 of
                                    # the requirement also when B comes out high from 18 dof)

faults: []                          # injected faults: corrupt_bytes, drop_frames, link_drop, hang, bump
