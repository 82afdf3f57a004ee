"""The policy protocol (SPEC section 4): policies see only their own observation rows,
the SB3 ``predict`` adapter, ``make_policy`` and its errors, per-row seeds."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cone_env.agents import AnalyticAttacker, AnalyticDefender
from cone_env.baselines import (
    CenterDefender,
    PureEvaderAttacker,
    PurePursuitDefender,
    RadialAttacker,
    RandomPolicy,
)

from cone_env.core import OBS_DIM, BatchGame, trial_seeds
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.policy import ROLES, ObsView, Policy, SB3Adapter, policy_seeds
from cone_env.registry import POLICY_NAMES, make_policy

PAPER = GameParams()
COARSE = {"dt": 0.1, "capture_radius": 0.1}

# the roles each named policy plays (SPEC section 4 and the paper's comparison)
PLAYS = {
    "analytic": ("defender", "attacker"),
    "analytic-full": ("defender",),
    "pure-pursuit": ("defender",),
    "pure-evader": ("attacker",),
    "radial": ("attacker",),
    "random": ("defender", "attacker"),
    "center": ("defender",),
    "learned": ("defender", "attacker"),
    "analytic-aware": ("attacker",),
}


def _random_obs(rng: np.random.Generator, n: int, params: GameParams) -> np.ndarray:
    """Well-formed observations: both positions in the environment, flags 0/1, the
    time on the step grid, attackers remaining a multiple of 1/N."""
    obs = np.zeros((n, OBS_DIM), dtype=np.float32)
    for j in (0, 2):
        r = rng.uniform(0.0, 1.0, n)
        th = rng.uniform(-params.phi, params.phi, n)
        obs[:, j] = r * np.cos(th)
        obs[:, j + 1] = r * np.sin(th)
    obs[:, 4] = rng.integers(0, 2, n)
    steps = rng.integers(0, params.max_engagement_steps, n)
    obs[:, 5] = steps * params.dt / params.max_engagement_time
    obs[:, 6] = rng.integers(1, params.num_attackers + 1, n) / params.num_attackers
    return obs


# ------------------------------------------------------------ own observation rows only
@pytest.mark.parametrize(
    "cls", [PurePursuitDefender, PureEvaderAttacker, RadialAttacker, CenterDefender]
)
def test_stateless_baselines_permute_with_their_rows(cls) -> None:
    """Row i's command depends on row i's observation only: permuting the rows of a
    batch permutes the commands, bit for bit, and each row equals a batch of one."""
    p = PAPER.replace(num_attackers=5)
    pol = cls(p, cls.roles[0])
    rng = np.random.default_rng(1)
    obs = _random_obs(rng, 64, p)
    perm = rng.permutation(64)
    pol.reset(64)
    a = pol.act(obs)
    pol.reset(64)
    b = pol.act(obs[perm])
    np.testing.assert_array_equal(b, a[perm])
    single = np.concatenate([pol.act(obs[i : i + 1]) for i in range(0, 64, 7)])
    np.testing.assert_array_equal(single, a[::7])
    assert a.shape == (64, 2) and np.isfinite(a).all()


def _record(params, seeds, defender, attacker):
    """Commands of every step of a batched run (as the evaluator steps it)."""
    b = len(seeds)
    game = BatchGame(params, b)
    game.reset(seeds)
    defender.reset(b, policy_seeds(seeds, "defender"))
    attacker.reset(b, policy_seeds(seeds, "attacker"))
    ud_log, ua_log, live_log = [], [], []
    while not game.done.all():
        obs_d, obs_a = game.observe()
        ud, ua = defender.act(obs_d), attacker.act(obs_a)
        ud_log.append(np.array(ud))
        ua_log.append(np.array(ua))
        live_log.append(~game.done)
        game.step(ud, ua)
    return np.array(ud_log), np.array(ua_log), np.array(live_log)


@pytest.mark.parametrize(
    ("phi", "pair"),
    [
        (math.pi / 3, ("analytic", "analytic")),
        (2.5, ("analytic", "analytic")),
        (math.pi / 3, ("pure-pursuit", "analytic")),
        (math.pi / 3, ("analytic", "pure-evader")),
    ],
    ids=["analytic-paper", "analytic-nonconvex", "pp-vs-analytic", "analytic-vs-pe"],
)
def test_stateful_policies_rows_are_independent(phi: float, pair: tuple[str, str]) -> None:
    """A batch of T rows plays exactly like T runs of one row: every command of every
    step is bit-identical (the analytic agents keep per-row state)."""
    p = PAPER.replace(phi=phi, num_attackers=4, **COARSE)
    seeds = trial_seeds(11, 5)

    def make():
        return make_policy(pair[0], "defender", p), make_policy(pair[1], "attacker", p)

    ud, ua, live = _record(p, seeds, *make())
    for i, s in enumerate(seeds):
        ud1, ua1, live1 = _record(p, [s], *make())
        n = len(live1)
        assert live[:, i].sum() == n and live1.all()
        np.testing.assert_array_equal(ud[:n, i], ud1[:, 0])
        np.testing.assert_array_equal(ua[:n, i], ua1[:, 0])


def test_scripted_policies_read_only_the_observation() -> None:
    """ObsView decodes exactly what the observation holds: positions in world units,
    the step-grid time and the attackers remaining."""
    p = PAPER.replace(num_attackers=6, **COARSE)
    g = BatchGame(p, 3)
    g.reset([1, 2, 3])
    for _ in range(7):
        g.step(np.full((3, 2), 0.3), -g.xa / np.linalg.norm(g.xa, axis=1, keepdims=True))
    obs_d, obs_a = g.observe()
    vd, va = ObsView.decode(obs_d, p), ObsView.decode(obs_a, p)
    np.testing.assert_allclose(vd.own, g.xd, atol=1e-5)
    np.testing.assert_allclose(vd.other, g.xa, atol=1e-5)
    np.testing.assert_allclose(va.own, g.xa, atol=1e-5)
    assert vd.visible.all()
    sensed = np.linalg.norm(g.xa - g.xd, axis=1) <= p.rho_a
    np.testing.assert_array_equal(va.visible, sensed)
    np.testing.assert_array_equal(va.other[~sensed], 0.0)
    np.testing.assert_allclose(vd.t, g.t_steps * p.dt, atol=1e-12)
    np.testing.assert_array_equal(vd.remaining, p.num_attackers - g.engagement)
    with pytest.raises(ValueError, match="shape"):
        ObsView.decode(np.zeros((3, 6)), p)


# ---------------------------------------------------------------------- SB3 adapter
@pytest.mark.parametrize("name", ["pure-pursuit", "analytic", "random"])
def test_sb3_adapter_predict_shapes_and_dtype(name: str) -> None:
    p = PAPER.replace(num_attackers=5)
    pol = make_policy(name, "defender", p)
    adapter = SB3Adapter(pol)
    rng = np.random.default_rng(2)
    obs = _random_obs(rng, 6, p)
    obs[:, 4] = 1.0
    act2, state = adapter.predict(obs, state=("s",), deterministic=True)
    assert act2.shape == (6, 2) and act2.dtype == np.float32
    assert state == ("s",)
    act1, state1 = adapter.predict(obs[0])
    assert act1.shape == (2,) and act1.dtype == np.float32
    assert state1 is None
    act1b, _ = adapter.predict(obs[0].astype(np.float64), episode_start=np.array([True]))
    assert act1b.shape == (2,) and act1b.dtype == np.float32
    for a in (act2, act1, act1b):
        assert np.isfinite(a).all() and (np.linalg.norm(a.reshape(-1, 2), axis=1) <= 1.5).all()


def test_sb3_adapter_matches_the_policy() -> None:
    p = PAPER.replace(num_attackers=5)
    pol = PurePursuitDefender(p, "defender")
    adapter = SB3Adapter(pol)
    obs = _random_obs(np.random.default_rng(3), 9, p)
    expected = pol.act(obs).astype(np.float32)
    np.testing.assert_array_equal(adapter.predict(obs)[0], expected)
    for i in range(9):
        np.testing.assert_array_equal(adapter.predict(obs[i])[0], expected[i])


# ---------------------------------------------------------------------- make_policy
def test_policy_names_are_the_documented_ones() -> None:
    assert set(POLICY_NAMES) == set(PLAYS)
    assert ROLES == ("defender", "attacker")


@pytest.mark.parametrize("name", list(PLAYS))
def test_make_policy_builds_every_name_for_its_roles(name: str) -> None:
    p = PAPER.replace(num_attackers=3)
    rng = np.random.default_rng(4)
    for role in PLAYS[name]:
        pol = make_policy(name, role, p)
        assert isinstance(pol, Policy)
        assert pol.role == role and pol.params == p
        obs = _random_obs(rng, 3, p)
        pol.reset(3, [1, 2, 3])
        u = pol.act(obs)
        assert u.shape == (3, 2) and np.isfinite(u).all()
    for role in set(ROLES) - set(PLAYS[name]):
        with pytest.raises(ValueError) as err:
            make_policy(name, role, p)
        assert name in str(err.value) and role in str(err.value)


def test_make_policy_classes() -> None:
    p = PAPER
    assert isinstance(make_policy("analytic", "defender", p), AnalyticDefender)
    assert isinstance(make_policy("analytic", "attacker", p), AnalyticAttacker)
    full = make_policy("analytic-full", "defender", p)
    assert isinstance(full, AnalyticDefender) and full.mode == "full"
    assert isinstance(make_policy("pure-pursuit", "defender", p), PurePursuitDefender)
    assert isinstance(make_policy("pure-evader", "attacker", p), PureEvaderAttacker)
    assert isinstance(make_policy("radial", "attacker", p), RadialAttacker)
    assert isinstance(make_policy("random", "attacker", p), RandomPolicy)
    assert isinstance(make_policy("center", "defender", p), CenterDefender)


def test_make_policy_passes_a_policy_through_and_checks_its_role() -> None:
    pol = RadialAttacker(PAPER, "attacker")
    assert make_policy(pol, "attacker", PAPER) is pol
    with pytest.raises(ValueError, match="defender"):
        make_policy(pol, "defender", PAPER)


def test_make_policy_unknown_name_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError) as err:
        make_policy("pure-persuit", "defender", PAPER)
    msg = str(err.value)
    assert "pure-persuit" in msg
    for name in POLICY_NAMES:
        assert name in msg


def test_make_policy_unknown_role() -> None:
    with pytest.raises(ValueError, match="goalie"):
        make_policy("analytic", "goalie", PAPER)
    with pytest.raises(ValueError, match="goalie"):
        RandomPolicy(PAPER, "goalie")


@pytest.mark.parametrize("spec", [42, None], ids=["int", "None"])
def test_make_policy_rejects_non_names_with_a_value_error(spec) -> None:
    """Bad input is reported as ValueError (like every other bad spec), not as an
    AttributeError from inside the lookup."""
    with pytest.raises(ValueError):
        make_policy(spec, "defender", PAPER)


def test_make_policy_missing_model_file(tmp_path: Path) -> None:
    missing = tmp_path / "nothing_here.zip"
    with pytest.raises(ValueError, match="not found"):
        make_policy(str(missing), "defender", PAPER)
    with pytest.raises(ValueError):
        make_policy(str(tmp_path), "attacker", PAPER)  # a directory is not a model file


def test_make_policy_corrupt_model_file(tmp_path: Path) -> None:
    junk = tmp_path / "m1.zip"
    junk.write_bytes(b"PK\x03\x04 this is not really a zip archive" + bytes(range(256)))
    with pytest.raises(ValueError, match="not a readable"):
        make_policy(str(junk), "defender", PAPER, trusted=True)
    truncated = tmp_path / "truncated.zip"
    good = tmp_path / "good.zip"
    with zipfile.ZipFile(good, "w") as zf:
        zf.writestr("data", json.dumps({"policy_class": "x"}))
    truncated.write_bytes(good.read_bytes()[:20])
    with pytest.raises(ValueError, match="not a readable"):
        make_policy(str(truncated), "attacker", PAPER, trusted=True)
    no_data = tmp_path / "no_data.zip"
    with zipfile.ZipFile(no_data, "w") as zf:
        zf.writestr("something_else", "1")
    with pytest.raises(ValueError, match="not a readable"):
        make_policy(str(no_data), "defender", PAPER, trusted=True)
    bad_json = tmp_path / "bad_json.zip"
    with zipfile.ZipFile(bad_json, "w") as zf:
        zf.writestr("data", "{not json")
    with pytest.raises(ValueError, match="not a readable"):
        make_policy(str(bad_json), "defender", PAPER, trusted=True)


def test_make_policy_zip_that_is_not_a_model(tmp_path: Path) -> None:
    """A well-formed zip with a JSON ``data`` entry that no SB3 algorithm can load."""
    fake = tmp_path / "fake.zip"
    with zipfile.ZipFile(fake, "w") as zf:
        zf.writestr("data", json.dumps({"policy_class": "PPO", "clip_range": 0.2}))
    with pytest.raises(ValueError, match=r"could not load .* as an SB3 PPO model"):
        make_policy(str(fake), "defender", PAPER, trusted=True)
    with zipfile.ZipFile(fake, "w") as zf:  # no field tells the algorithm
        zf.writestr("data", json.dumps({"policy_class": "x"}))
    with pytest.raises(ValueError, match="cannot tell which SB3 algorithm"):
        make_policy(str(fake), "defender", PAPER, trusted=True)


def test_evaluate_reports_a_corrupt_model_as_value_error(tmp_path: Path) -> None:
    junk = tmp_path / "m.zip"
    junk.write_text("garbage")
    with pytest.raises(ValueError):
        evaluate(str(junk), "analytic", PAPER, trials=1, attackers=1)


# ---------------------------------------------------------------------- policy seeds
def test_policy_seeds_are_per_row_and_per_role() -> None:
    seeds = trial_seeds(5, 6)
    d = policy_seeds(seeds, "defender")
    a = policy_seeds(seeds, "attacker")
    assert len(d) == len(a) == 6
    assert len(set(d) | set(a)) == 12  # all different
    assert [policy_seeds([s], "defender")[0] for s in seeds] == d
    assert policy_seeds(list(reversed(seeds)), "attacker") == list(reversed(a))
    assert policy_seeds(seeds, "defender") == d  # deterministic
    with pytest.raises(ValueError):
        policy_seeds(seeds, "goalie")


def test_policy_reset_checks_the_number_of_seeds() -> None:
    pol = RandomPolicy(PAPER, "defender")
    with pytest.raises(ValueError):
        pol.reset(3, [1, 2])


def test_act_checks_the_observation_shape() -> None:
    pol = RadialAttacker(PAPER, "attacker")
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros(7, dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros((2, 6), dtype=np.float32))
