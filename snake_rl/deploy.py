"""Run an exported policy (``python -m snake_rl.export``) on NumPy observations:

    from snake_rl.deploy import Policy
    policy = Policy("RUN_DIR/export/torchscript-last")      # or its policy.pt / policy.onnx
    action = policy(observation)                           # (obs,) -> (act,), (B, obs) -> (B, act)

A TorchScript export needs only torch, an ONNX export only onnxruntime (``pip install
'snake_rl[deploy]'``); neither imports torchrl, tensordict, Hydra or OmegaConf. ``policy.json``
beside the model file gives the observation and action layout (:attr:`Policy.layout`, see
docs/deploy.md). Neither format is read through Python's pickle: a TorchScript archive holds
TorchScript code and tensors, an ONNX file a graph.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Optional

import numpy as np

from snake_rl.errors import UserError

LAYOUT_FILE = "policy.json"
#: Version of the policy.json layout this module reads.
LAYOUT_VERSION = 1
MODEL_FILES = {"torchscript": "policy.pt", "onnx": "policy.onnx"}


class DeployError(UserError):
    """A policy that cannot be loaded or an observation it cannot take; the message says which."""


def _read_layout(folder: Path) -> dict:
    path = folder / LAYOUT_FILE
    if not path.is_file():
        raise DeployError(f"{path}: no such file; export the run with python -m snake_rl.export RUN_DIR --format ...")
    try:
        info = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise DeployError(f"{path}: not valid JSON ({exc}); export the run again") from exc
    if not isinstance(info, dict) or info.get("layout_version") != LAYOUT_VERSION:
        got = info.get("layout_version") if isinstance(info, dict) else None
        raise DeployError(f"{path}: layout_version {got!r}, this snake_rl reads {LAYOUT_VERSION}; export the run again")
    if info.get("format") not in MODEL_FILES:
        raise DeployError(f"{path}: format {info.get('format')!r}, allowed {sorted(MODEL_FILES)}")
    return info


class Policy:
    """An exported policy: ``policy(observation) -> action`` for NumPy arrays.

    Args:
        path: an export folder (``policy.json`` and the model file), or the model file in one.
        threads: intra-op threads (ONNX: this session's; TorchScript: ``torch.set_num_threads``,
            process-wide); None leaves the runtime's default.

    Attributes: ``layout`` (policy.json), ``format``, ``obs_dim``, ``action_dim``, ``low`` and
    ``high`` (action bounds), ``dtype`` (the model's input dtype; observations are cast to it).
    """

    def __init__(self, path, threads: Optional[int] = None) -> None:
        path = Path(path)
        if not path.exists():
            raise DeployError(f"{path}: no such file or folder (an export folder, or its policy.pt / policy.onnx)")
        folder = path if path.is_dir() else path.parent
        self.layout = _read_layout(folder)
        self.format = self.layout["format"]
        self.file = folder / MODEL_FILES[self.format]
        if not path.is_dir() and path != self.file:
            raise DeployError(f"{path}: {folder / LAYOUT_FILE} describes {self.file.name} ({self.format})")
        if not self.file.is_file():
            raise DeployError(f"{self.file}: no such file (named by {folder / LAYOUT_FILE}); export the run again")
        self.obs_dim = int(self.layout["observation"]["size"])
        self.action_dim = int(self.layout["action"]["size"])
        self.dtype = np.dtype(self.layout["dtype"])
        self.low = np.asarray(self.layout["action"]["low"], dtype=self.dtype)
        self.high = np.asarray(self.layout["action"]["high"], dtype=self.dtype)
        if threads is not None and threads < 1:
            raise DeployError(f"threads must be >= 1 or None, got {threads}")
        self._run = self._load_onnx(threads) if self.format == "onnx" else self._load_torchscript(threads)

    def _load_torchscript(self, threads):
        import torch

        if threads is not None:
            torch.set_num_threads(threads)
        try:
            with warnings.catch_warnings():  # torch 2.13 deprecates TorchScript; it still loads
                warnings.filterwarnings("ignore", message=r".*torch\.jit\.\w+` is deprecated")
                module = torch.jit.load(str(self.file), map_location="cpu").eval()
        except Exception as exc:  # not a TorchScript archive (a torch.save pickle, a damaged file, ...)
            raise DeployError(
                f"{self.file}: not a TorchScript policy ({type(exc).__name__}: "
                f"{str(exc).splitlines()[0] if str(exc) else ''}); export the run again"
            ) from exc

        def run(x: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return module(torch.from_numpy(x)).numpy()

        return run

    def _load_onnx(self, threads):
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise DeployError(f"{self.file}: an ONNX policy needs onnxruntime: pip install 'snake_rl[deploy]'") from exc
        options = ort.SessionOptions()
        if threads is not None:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        try:
            session = ort.InferenceSession(str(self.file), options, providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise DeployError(
                f"{self.file}: not an ONNX policy ({type(exc).__name__}: {exc}); export the run again"
            ) from exc
        name = session.get_inputs()[0].name

        def run(x: np.ndarray) -> np.ndarray:
            return session.run(None, {name: x})[0]

        return run

    def __call__(self, observation) -> np.ndarray:
        """The action for one observation ``(obs_dim,)`` -> ``(action_dim,)`` or a batch
        ``(B, obs_dim)`` -> ``(B, action_dim)``, in the model's dtype."""
        x = np.asarray(observation)
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise DeployError(
                f"observation has shape {x.shape}; this policy takes ({self.obs_dim},) or "
                f"(B, {self.obs_dim}) (layout: {[f['name'] for f in self.layout['observation']['fields']]})"
            )
        x = np.ascontiguousarray(x, dtype=self.dtype)
        if x.ndim == 1:
            return self._run(x[None])[0]
        return self._run(x)

    def __repr__(self) -> str:
        return f"Policy({str(self.file)!r}, format={self.format}, obs_dim={self.obs_dim}, action_dim={self.action_dim})"
