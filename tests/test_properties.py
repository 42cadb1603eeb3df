"""Property-based drills (hypothesis): random shapes, dtypes, NaN/inf and huge values thrown at the policy, the
env, the arm's safety layer and the reference converter. Each answers with a valid result or an error that
names what is wrong; nothing non-finite is ever sent to the arm and no file is half-written."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lerobot_avoid_everything.robot import constants as C

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
values = st.one_of(
    st.floats(-3, 3),
    st.sampled_from([np.nan, np.inf, -np.inf, 1e6, -1e6, 1e300, 0.0]),
)


def arrays(shape):
    return hnp.arrays(np.float64, shape, elements=values)


@pytest.fixture(scope="module")
def tiny_policy(scene_policy, tiny_overrides):
    return scene_policy(deterministic=True, **tiny_overrides)


def _named(message: str, names) -> bool:
    return any(n in message for n in names)


@SETTINGS
@given(
    state=st.one_of(arrays(st.just((2, 7))), arrays(st.sampled_from([(2, 6), (2, 7), (7,), (1, 7)]))),
    target=arrays(st.sampled_from([(2, 7), (2, 4), (3, 7)])),
    dtype=st.sampled_from([torch.float32, torch.float64, torch.int64, torch.bool]),
)
def test_policy_answers_or_names_the_key(tiny_policy, state, target, dtype):
    cub = torch.zeros(2, 40, 10)
    cub[:, 0] = torch.tensor([0.6, 0.0, 0.2, 1, 0, 0, 0, 0.2, 0.2, 0.2])
    obs = {
        "observation.state": torch.as_tensor(state).to(dtype),
        "observation.target": torch.as_tensor(target, dtype=torch.float32),
        "observation.goal": torch.as_tensor(C.NEUTRAL_CONFIG, dtype=torch.float32).expand(2, 7),
        "observation.scene.cuboids": cub,
        "observation.scene.cylinders": torch.zeros(2, 16, 9),
    }
    try:
        action = tiny_policy.select_action(obs)
    except (ValueError, KeyError) as e:
        assert _named(str(e), [*obs, "batch"]), str(e)
        return
    assert action.shape == (2, 7) and torch.isfinite(action).all()
    assert bool(C.within_limits(action.double(), 1e-5).all())


@pytest.fixture(scope="module")
def env():
    from lerobot_avoid_everything.sim.env import AvoidEverythingEnv

    e = AvoidEverythingEnv(task="tabletop")
    e.reset(seed=0)
    yield e
    e.close()


@SETTINGS
@given(action=st.one_of(arrays(st.just((7,))), arrays(st.sampled_from([(6,), (1, 7), (8,), (7, 1)]))))
def test_env_step_executes_or_names_the_action(env, action):
    try:
        obs, *_ = env.step(action)
    except ValueError as e:
        assert "action" in str(e)
        return
    q = obs["agent_pos"]
    assert np.isfinite(q).all() and bool(C.within_limits(torch.as_tensor(q, dtype=torch.float64), 1e-5))
    np.testing.assert_allclose(q, np.clip(action.reshape(-1), C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER), atol=1e-5)


@SETTINGS
@given(
    start=arrays(st.just((7,))),
    targets=st.lists(st.one_of(arrays(st.just((7,))), arrays(st.sampled_from([(6,), (8,)]))), min_size=1, max_size=6),
    gaps=st.lists(st.floats(0.0, 0.2), min_size=6, max_size=6),
)
def test_the_safety_layer_never_sends_anything_unsafe(start, targets, gaps):
    from lerobot_avoid_everything.real.safety import StepLimiter, StepLimits, UnsafeCommandError

    clock = [0.0]
    limits = StepLimits(dt=0.04)
    reading = np.clip(C.NEUTRAL_CONFIG + np.nan_to_num(start, posinf=9, neginf=-9) * 0.01, -10, 10)
    try:
        limiter = StepLimiter(limits, reading if np.isfinite(start).all() else start, lambda: clock[0])
    except UnsafeCommandError as e:
        assert "joint" in str(e)
        return
    for target, gap in zip(targets, gaps, strict=False):
        clock[0] += gap
        last = limiter.q_cmd.copy()
        try:
            sent = limiter(target)
        except UnsafeCommandError as e:
            assert "joint" in str(e) or "shape" in str(e)
            continue
        assert np.isfinite(sent).all() and bool(C.within_limits(torch.as_tensor(sent), 0.0))
        assert (np.abs(sent - last) <= limits.max_velocity * min(gap, limits.dt) + 1e-9).all()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(poison=st.sampled_from([np.nan, np.inf, 1e6, -10.0, 0.0]), where=st.sampled_from(["traj", "quat", "dims"]))
def test_the_converter_writes_all_or_nothing(tmp_path_factory, poison, where):
    import h5py

    from dataset_builders.convert_reference import main as convert_main

    tmp = tmp_path_factory.mktemp("convert")
    n, horizon = 2, 10
    sols = np.tile(np.linspace(-0.2, 0.2, horizon)[None, :, None], (n, 1, 7)) + C.NEUTRAL_CONFIG
    quats = np.tile([1.0, 0, 0, 0], (n, 1, 1))
    dims = np.full((n, 1, 3), 0.1)
    {"traj": sols[1, 3], "quat": quats[0, 0], "dims": dims[1, 0]}[where][0] = poison
    with h5py.File(tmp / "ref.hdf5", "w") as f:
        f["global_solutions"], f["global_solutions_lengths"] = sols, np.full(n, horizon)
        f["cuboid_centers"], f["cuboid_dims"], f["cuboid_quaternions"] = np.zeros((n, 1, 3)), dims, quats
        for k, w in (
            ("cylinder_centers", 3),
            ("cylinder_radii", 1),
            ("cylinder_heights", 1),
            ("cylinder_quaternions", 4),
        ):
            f[k] = np.zeros((n, 1, w))
    try:
        convert_main([str(tmp / "ref.hdf5"), "--root", str(tmp / "out")])
    except SystemExit as e:
        assert e.code == 2
        assert not (tmp / "out").exists() and not (tmp / "out.partial").exists()
        return
    assert (tmp / "out" / "meta" / "info.json").exists() and not (tmp / "out.partial").exists()
