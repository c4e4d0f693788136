"""Classical controllers of the snake arm (batched torch) and the closed-loop simulator.

One interface for all (:class:`~snake_rl.controllers.base.Controller`): ``reset(batch_size)`` and
``controller(state, reference) -> torque``, saturated at ``tau_max``. See ``docs/controllers.md``.
"""

from snake_rl.controllers.base import DEFAULT_DT, DEFAULT_TAU_MAX, Controller, ControllerStack
from snake_rl.controllers.bpnn_pid import BPNNPID, BPNNConfig
from snake_rl.controllers.computed_torque import ComputedTorque, wrong_model
from snake_rl.controllers.fwa import FWAResult, fwa_minimize
from snake_rl.controllers.pid import PID, ModelTerms
from snake_rl.controllers.simulate import closed_loop, sample_trajectories, tracking_errors
from snake_rl.controllers.tuning import TunedBPNN, default_fwa_bpnn_pid, fwa_bpnn_pid, itae, tune_bpnn_pid

__all__ = [
    "Controller",
    "ControllerStack",
    "PID",
    "ModelTerms",
    "ComputedTorque",
    "wrong_model",
    "BPNNPID",
    "BPNNConfig",
    "fwa_minimize",
    "FWAResult",
    "TunedBPNN",
    "tune_bpnn_pid",
    "fwa_bpnn_pid",
    "default_fwa_bpnn_pid",
    "itae",
    "closed_loop",
    "tracking_errors",
    "sample_trajectories",
    "DEFAULT_DT",
    "DEFAULT_TAU_MAX",
]
