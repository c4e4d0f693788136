"""Classical controllers of the snake arm (batched torch) and the closed-loop simulator.

One interface for all (:class:`~snake_rl.controllers.base.Controller`): ``reset(batch_size)`` and
``controller(state, reference) -> torque``, saturated at ``tau_max``. See ``docs/controllers.md``.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`).
"""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.controllers.base": ["DEFAULT_DT", "DEFAULT_TAU_MAX", "Controller", "ControllerStack"],
        "snake_rl.controllers.bpnn_pid": ["BPNNPID", "BPNNConfig"],
        "snake_rl.controllers.computed_torque": ["ComputedTorque", "wrong_model"],
        "snake_rl.controllers.fwa": ["FWAResult", "fwa_minimize"],
        "snake_rl.controllers.pid": ["PID", "ModelTerms"],
        "snake_rl.controllers.simulate": ["closed_loop", "sample_trajectories", "tracking_errors"],
        "snake_rl.controllers.tuning": ["TunedBPNN", "default_fwa_bpnn_pid", "fwa_bpnn_pid", "itae", "tune_bpnn_pid"],
    },
)
