# The ideal plant: the robot is the nominal model, read exactly and without delay (every effect off).
# Schema: snake_rl.controllers.plant.PlantConfig; see docs/plant.md.
name: ideal
encoder_offset: 0.0
link_length_error: 0.0
link_mass_error: 0.0
payload_mass: 0.0
joint_stiffness: null
backlash: 0.0
coulomb_friction: 0.0
viscous_friction: 0.0
load_friction: 0.0
tau_max: null
control_delay: 0
encoder_resolution: 0.0
velocity: "true"
tracker_noise: 0.0
tracker_latency: 0
friction_sweeps: 4
