# The virtual stand's stand parameters: the stand file of `./bacal demo` and demo.launch.py, read
# by every node under the stand file the virtual stand writes for its scenario (which sets the
# scenario's attested quantities and plan over these). Every parameter of the estimator is here
# with a comment (docs/interface.md §2); the values of delta_arcsec, g_local_mps2 and level_arcsec
# are what the default scenario tells the estimator, NOT a real stand's. For the real stand copy
# this file, enter the attested values and give it to `./bacal run --config STAND.yaml` or to
# `ros2 launch bacal_bringup stand.launch.py params_file:=STAND.yaml`.
# The '/**' section is read by every node: it holds what the estimator and the accelerometer
# driver must agree on. The bacal_estimator section is the estimator's alone (move a key to '/**'
# to give it to every node).
# ROS 2 typing: write floats with a decimal point (45.0, not 45), or the node refuses them.
/**:
  ros__parameters:
    frame_id: accel_block           # block frame id: the accel driver's header.frame_id; the estimator rejects windows in another frame
bacal_estimator:
  ros__parameters:
    # --- stand (must be known; docs/method.md §1.6, §3.2) ---
    gamma_deg: 45.0                 # nominal angle between each face trace and the table axis, deg
    delta_arcsec: 25.3              # attested Delta: horizontal angle between faces minus 2 gamma, arcsec
    g_local_mps2: 9.81921           # local gravity from the gravimetric survey, m/s^2 (St Petersburg)
    level_arcsec: [0.1, -0.2]       # [lambda_1, lambda_2] face-3 level readings per set-up, arcsec; settable during the run
    chi_mode: estimate              # axis elevation chi: 'estimate' (biases continuous) or 'fixed' (per-face biases)
    chi_arcsec: 0.0                 # attested chi, arcsec (the virtual stand writes its true chi); required when chi_mode is 'fixed'; with 'estimate' the chi of the alternative estimate made on a bias jump
    # --- dwell detection ---
    settle_s: 60.0                  # table still this long before averaging starts, s
    dwell_s: 200.0                  # averaging interval per position, s
    still_tolerance_arcsec: 5.0     # half width of the band the reading must stay in to be still, arcsec
    still_velocity_arcsec_s: 10.0   # largest |table velocity| counted as still, arcsec/s
    max_angle_gap_s: 5.0            # largest gap between table readings while averaging, s (or (1 - min_coverage) * dwell_s if longer)
    min_windows: 10                 # fewest accelerometer windows per dwell
    min_coverage: 0.9               # fraction of dwell_s the averaged windows must span
    variance_alpha: 0.0001          # false-rejection probability of the window-variance test per channel
    # noise_floor_ug: 0.5           # flicker floor B of the block's Allan deviation, added as B^2 to each dwell's variance, ug; unset: estimated from the run
    reorder_horizon_s: 1.0          # both streams must be this far past a message before it is used, s
    second_reading_tolerance_arcsec: 0.0  # display-only table (driver protocol bacal-display/1): reject a dwell whose end reading differs from its first by more, arcsec (e.g. 2.0); 0: the table has a data link
    # --- plan ---
    plan: thesis                    # 'thesis' (0 +-45 and 180 +-45, each once) or 'time_symmetric'
    plan_step_deg: 15.0             # step between positions, deg
    plan_half_range_deg: 45.0       # half width of each range around 0 and 180 deg, deg
    plan_tolerance_deg: 1.0         # a dwell within this of a planned angle counts for it, deg
    # --- model options (docs/method.md §4.3-§4.6) ---
    initializer: polar              # 'polar' (robust to large misalignment) or 'nominal'
    max_iterations: 10              # iteration cap of the two-step estimator
    sigma_phi_arcsec: 0.2           # table angle noise 1 sigma, arcsec
    drift: false                    # estimate per-channel linear drift (use with plan time_symmetric)
    kalman: information             # step (a): 'information' form or 'filterpy' sequential KF
    # --- consider priors of the known quantities (docs/method.md §6.2) ---
    lambda_sigma_arcsec: 0.5        # 1 sigma of each level reading, arcsec
    delta_sigma_arcsec: 0.5         # 1 sigma of the attested Delta, arcsec
    g_sigma_ppm: 1.0                # 1 sigma of local gravity, ppm
    chi_sigma_arcsec: 0.5           # 1 sigma of the attested chi_arcsec, arcsec
    # --- node ---
    output_dir: ''                  # run folder for calibration.yaml; '' publishes the result topic only
    drive_table: false              # publish /bacal/turntable/target for a motorised table
    estimate_on_complete: true      # estimate as soon as both faces are complete
    status_period_s: 1.0            # status and diagnostics period, s
    clock_stall_s: 3.0              # on sim time: wall s without a /clock advance reported as a stall
