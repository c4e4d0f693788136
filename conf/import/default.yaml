# The default column mapping of `python -m snake_rl.data.import` (snake_rl.data.importing.ImportMapping;
# every field documented in docs/data.md, "Importing a robot's logs"). Copy it, change the names and
# units to your logger's, and pass it with --mapping FILE.yaml. These defaults are the columns that
# snake_rl.data.export.export_table writes, so an exported database imports back unchanged.
columns:
  # seconds (units.time) since any origin; each run is shifted to start at 0
  time: t
  # a column that names the run (one database row per run, in order of first appearance);
  # null or a column absent from the file: each file is one run
  run: run
  # a column with a run's name (trajectory_names); null or absent: the run value, or the file name
  name: name
  # tip positions, world frame (x, y, z; y up), the arm's base at the origin, in units.position
  x_des: [x_des_x, x_des_y, x_des_z]
  x_meas: [x_meas_x, x_meas_y, x_meas_z]
  # the set-point the controller was given; absent: it tracked the desired tip (x_set = x_des)
  x_set: [x_set_x, x_set_y, x_set_z]
  # the true tip (simulations only); absent: the measured tip stands for it
  x_tip: [x_tip_x, x_tip_y, x_tip_z]
  # joint readings (units.angle), their rates, references and torques: a template with {i} =
  # 0 .. 2N - 1 in the order alpha_1, beta_1, ..., alpha_N, beta_N, or a list of 2N names;
  # absent columns are stored as zeros and listed in database.json (extra.import.absent)
  q: "q_{i}"
  qd: "qd_{i}"
  q_ref: "q_ref_{i}"
  torque: "torque_{i}"
units:
  time: s          # s | ms
  position: m      # m | cm | mm
  angle: rad       # rad | deg (qd, q_ref follow it: rad/s or deg/s)
  torque: N m      # N m | N mm
# the nominal arm (the calibration's model and the reach check); base at the origin
arm:
  n_links: 10
  link_length: 0.1
  link_mass: 0.1
# what drove the robot while it logged (stored as the database's controller)
controller: unknown
dtype: float32
validation:
  # largest relative deviation of a time step from the log's sample time (without --resample)
  dt_tolerance: 0.01
  # seconds: the longest hole (NaN cells, or a time step) --resample bridges by linear interpolation
  max_gap: 0.1
  # metres beyond the arm's reach (sum of link lengths) a position may lie (sensor noise, tool offset)
  reach_margin: 0.05
  # a run whose desired tip stays within this fraction of the reach of the base is refused (metres logged as mm)
  min_extent: 0.01
# --residual: a log of the residual MDP (set-point offsets applied on top of the controller;
# snake_rl.data.residual_import, docs/data.md "Importing a residual log"), read into a residual log
# (the layout of python -m snake_rl.data.build_residual). Positions and offsets in units.position.
residual:
  # the row (path) a run follows: integer ids are kept, names are numbered in order of first
  # appearance; null or absent: each run is its own row
  trajectory: trajectory
  # the offset applied from this sample to the next (x_set - x_des); null or absent: x_set - x_des
  # from columns.x_set (one of the two is needed); a run's last value is not used
  offset: [offset_x, offset_y, offset_z]
  # the desired tip h samples ahead ({h} each of lookahead, {axis} x, y, z); null or absent: the
  # desired column shifted by h samples (a run's last max(lookahead) samples then start no transition)
  ahead: "ahead_{h}_{axis}"
  # the behaviour policy's part of the offset (a mix excitation); null or absent: zeros
  behaviour: [behaviour_x, behaviour_y, behaviour_z]
  # the true tip error |x_tip - x_des| (m; simulations only); null or absent: the measured error
  tip_error: tip_error
  # the MDP the log is read into (the closed-loop env's fields of the same names)
  lookahead: [1, 5, 10]
  feature_scale: 0.01
  offset_bound: 0.03
  samples_per_episode: 100
  reward: x_meas
  # what chose the offsets (stored as the log's excitation) and its amplitude in metres (null: unknown)
  excitation: unknown
  excitation_amplitude: null
