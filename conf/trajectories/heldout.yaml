# The default held-out trajectories of the data-driven closed-loop evaluation
# (python -m snake_rl.evaluation RUN_DIR --trajectories FILE.yaml): a list of
# {name: <snake_rl.trajectories.make_trajectory name>, duration: <s>, <its keyword arguments>}.
# Disjoint from every database build: the random splines' seeds (1001, 1002) are outside the
# builder's draws, and the set has shapes and planes the builder never draws (tilted planes, a
# square of straight segments with corners, a 3:2 Lissajous). Positions in m, times in s.
- {name: random_spline, duration: 100.0, seed: 1001}
- {name: random_spline, duration: 100.0, seed: 1002}
- {name: circle, duration: 100.0, center: [0.1, 0.55, 0.1], radius: 0.2, plane: [1.0, 1.0, 0.0], period: 80.0}
- {name: ellipse, duration: 100.0, center: [-0.1, 0.6, 0.0], semi_axes: [0.25, 0.1], plane: [0.0, 1.0, 1.0], period: 60.0}
- {name: waypoints, duration: 100.0, points: [[-0.2, 0.5, 0.2], [0.2, 0.5, 0.2], [0.2, 0.5, -0.2], [-0.2, 0.5, -0.2]], segment_time: 25.0, loop: true}
- {name: lissajous, duration: 100.0, center: [0.0, 0.7, 0.0], amplitudes: [0.2, 0.15], freqs: [3, 2], plane: xz, period: 100.0}
