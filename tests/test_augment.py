"""Symmetry augmentation of replay samples (``buffer.augment=reflection``): the snake arm's mirror is
a symmetry of its physics (checked on the env itself, both kinematic models), the transform
reflects the rows it draws and nothing else, and configs where the mirror is no symmetry are refused."""

import pytest
import torch
from tensordict import TensorDict

from snake_rl.config import compose, validate
from snake_rl.data.augment import RandomReflection, Reflection
from snake_rl.errors import ConfigError
from snake_rl.tasks import get_task
from snake_rl.training.state import make_buffer

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def _step_from(env, q, qd, action):
    td = env.reset(TensorDict({"q": q, "qd": qd}, batch_size=[q.shape[0]]), set_state=True)
    td["action"] = action
    return td["observation"], env.step(td)["next"]


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
@pytest.mark.parametrize("joints", ["geared", "light"])
def test_the_arm_mirror_maps_each_transition_onto_a_transition(kinematics, joints):
    """From the mirrored state under the mirrored torque the env reaches the mirrored next state
    with the same reward: what makes a reflected replay row a valid transition. A sign vector that
    also flips a pitch (gravity acts on the pitches) is not a symmetry: the check can fail."""
    cfg = validate(
        compose(
            ["+experiment=model_based", f"env.kinematics={kinematics}", f"env.joints={joints}", "env.dtype=float64"]
        )
    )
    task = get_task(cfg.env.kind)
    refl = task.reflection(cfg.env)
    env = task.make_env(cfg.env, 64, seed=0)
    g = torch.Generator().manual_seed(3)
    q = (torch.rand(32, 4, generator=g, dtype=torch.float64) * 2 - 1) * 1.5
    qd = (torch.rand(32, 4, generator=g, dtype=torch.float64) * 2 - 1) * 2.0
    a = (torch.rand(32, 4, generator=g, dtype=torch.float64) * 2 - 1) * 5.0

    def mirrored_error(obs_sign, action_sign):
        s_obs = torch.as_tensor(obs_sign, dtype=torch.float64)
        s_act = torch.as_tensor(action_sign, dtype=torch.float64)
        obs, nxt = _step_from(
            env, torch.cat([q, q * s_obs[:4]]), torch.cat([qd, qd * s_obs[4:]]), torch.cat([a, a * s_act])
        )
        o = nxt["observation"]
        return (
            (obs[32:] - obs[:32] * s_obs).abs().max().item(),
            (o[32:] - o[:32] * s_obs).abs().max().item(),
            (nxt["reward"][32:] - nxt["reward"][:32]).abs().max().item(),
        )

    assert max(mirrored_error(refl.obs_sign, refl.action_sign)) < 1e-9
    pitch_too = [-1.0] * 4
    assert mirrored_error(pitch_too * 2, pitch_too)[1] > 1e-3


def test_random_reflection_flips_the_drawn_rows_and_nothing_else():
    refl = Reflection(obs_sign=[-1.0, 1.0], action_sign=[1.0, -1.0, -1.0])
    n = 4000
    td = TensorDict(
        {
            "observation": torch.tensor([[2.0, 3.0]]).expand(n, 2).clone(),
            "action": torch.tensor([[1.0, 2.0, 3.0]]).expand(n, 3).clone(),
            ("next", "observation"): torch.tensor([[5.0, 7.0]]).expand(n, 2).clone(),
            ("next", "reward"): torch.full((n, 1), -1.5),
        },
        batch_size=[n],
    )
    torch.manual_seed(0)
    out = RandomReflection(refl)(td.clone())
    flipped = out["observation"][:, 0] < 0
    assert 0.45 < flipped.double().mean().item() < 0.55
    assert torch.equal(out["observation"][flipped], torch.tensor([[-2.0, 3.0]]).expand(int(flipped.sum()), 2))
    assert torch.equal(out["next", "observation"][flipped], torch.tensor([[-5.0, 7.0]]).expand(int(flipped.sum()), 2))
    assert torch.equal(out["action"][flipped], torch.tensor([[1.0, -2.0, -3.0]]).expand(int(flipped.sum()), 3))
    kept = ~flipped
    for key in ("observation", "action", ("next", "observation")):
        assert torch.equal(out[key][kept], td[key][kept])
    assert torch.equal(out["next", "reward"], td["next", "reward"])  # rewards are invariant
    assert torch.equal(RandomReflection(refl, p=0.0)(td.clone())["action"], td["action"])
    assert torch.equal(
        RandomReflection(refl, p=1.0)(td.clone())["action"], td["action"] * torch.tensor([1.0, -1.0, -1.0])
    )


def test_random_reflection_refuses_bad_signs_and_shapes():
    with pytest.raises(ValueError, match="obs_sign must be a vector of \\+1 / -1"):
        RandomReflection(Reflection(obs_sign=[0.5, 1.0], action_sign=[1.0]))
    with pytest.raises(ValueError, match="p must be in"):
        RandomReflection(Reflection(obs_sign=[1.0], action_sign=[1.0]), p=1.5)
    td = TensorDict(
        {"observation": torch.ones(3, 4), ("next", "observation"): torch.ones(3, 4), "action": torch.ones(3, 2)}, [3]
    )
    with pytest.raises(ValueError, match="'observation' has 4 entries, the reflection's signs 2"):
        RandomReflection(Reflection(obs_sign=[1.0, -1.0], action_sign=[1.0, -1.0]))(td)


def test_the_buffer_of_a_run_with_augment_reflects_its_samples():
    cfg = validate(compose(["+experiment=model_based", "buffer.augment=reflection", "agent.batch_size=2000"]))
    rb = make_buffer(cfg, torch.device("cpu"))
    obs = torch.arange(1.0, 9.0).expand(50, 8).clone()
    rb.extend(
        TensorDict(
            {
                "observation": obs,
                "action": torch.ones(50, 4),
                ("next", "observation"): obs.clone(),
                ("next", "reward"): -torch.ones(50, 1),
            },
            batch_size=[50],
        )
    )
    s = rb.sample()
    yaw_flipped = s["observation"][:, 0] < 0
    assert 0.4 < yaw_flipped.double().mean().item() < 0.6
    assert torch.equal(s["action"][yaw_flipped][:, 0], -torch.ones(int(yaw_flipped.sum())))
    assert bool((s["observation"][:, 1::2] > 0).all())  # pitches and pitch rates never flip
    plain = make_buffer(validate(compose(["+experiment=model_based", "agent.batch_size=64"])), torch.device("cpu"))
    plain.extend(TensorDict({"observation": obs, "action": torch.ones(50, 4)}, batch_size=[50]))
    assert bool((plain.sample()["observation"] > 0).all())


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["+experiment=model_based_disturbed"], "env.disturbance among none, gaussian, steps"),
        (["+experiment=model_based", "env.q_target=[0.1,0.2,0.0,0.0]"], "every yaw entry of env.q_target 0"),
        (["+experiment=model_based", "env.q_target_range=[-0.5,0.5]"], "env.q_target_range=null"),
        (["+experiment=model_based", "env.extra_obs=[tip]"], "env.extra_obs=\\[\\]"),
        (["+experiment=data_driven"], "buffer.augment must be none for env.kind=dataset_tracking"),
    ],
)
def test_configs_without_the_symmetry_are_refused(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose([*overrides, "buffer.augment=reflection"]))


def test_a_pitch_only_target_keeps_the_symmetry():
    cfg = validate(compose(["+experiment=model_based", "env.q_target=[0.0,0.3,0.0,-0.2]", "buffer.augment=reflection"]))
    assert list(get_task(cfg.env.kind).reflection(cfg.env).action_sign) == [-1.0, 1.0, -1.0, 1.0]
