# A realistic robot of this size (10 links, 1 m, 10 N m servos, motion-capture tip tracker): the
# defaults of snake_rl.controllers.plant.PlantConfig, each from docs/plant.md ("Sources")
# (docs/plant.md gives the source of every value). Drawn once per plant_seed.
name: realistic
encoder_offset: 0.008726646259971648   # rad, U(+-0.5 deg) per axis: magnetic encoder error after zeroing
link_length_error: 3.0e-4              # m, U(+-0.3 mm) per link: ISO 2768-1 class m
link_mass_error: 0.1                   # relative, U(+-10 %) per link (engineering estimate)
payload_mass: 0.02                     # kg at the tip, unknown to the controller (engineering estimate)
joint_stiffness: 5000.0                # N m/rad per axis, quasi-static (harmonic drive size 11-14); null: rigid
backlash: 0.002908882086657216         # rad total dead band per axis (10 arcmin)
coulomb_friction: 0.3                  # N m per axis
viscous_friction: 0.05                 # N m s/rad per axis
load_friction: 0.0                     # Coulomb friction per N m of |torque| (sources: optional 0.15)
tau_max: 10.0                          # N m actuator limit per axis; null: unlimited
control_delay: 1                       # control periods (10 ms) from encoder read to torque
encoder_resolution: 1.5339807878856412e-05  # rad per count (4096 counts/turn x 100:1 gear)
velocity: finite_difference            # the controller's velocity: finite_difference of readings | true
tracker_noise: 1.0e-4                  # m std per axis of the tip tracker
tracker_latency: 1                     # control periods of tracker latency
friction_sweeps: 4                     # Gauss-Seidel sweeps of the dry-friction solve (numerical)
