"""Issue 17's pieces: policy files that run no code, the MLP and parametric policies,
the closed-loop labeller, the imitation and CMA-ES scripts, and the ``learned`` name."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from cone_env.agents import AnalyticDefender
from cone_env.baselines.parametric import InterceptDefender, ScoredAttacker, make_parametric
from cone_env.baselines.policy_file import (
    MLPPolicy,
    features,
    load_policy_file,
    read_policy_file,
    save_policy_file,
)

from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.registry import learned_model_path, make_policy
from cone_env.theory import capture_point, capture_probability

ROOT = Path(__file__).resolve().parents[1]
P = GameParams()


def _script(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(f"cone_{name}", ROOT / "scripts" / f"{name}.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[f"cone_{name}"] = mod
    spec.loader.exec_module(mod)
    return mod


imitate = _script("imitate")
search_cma = _script("search_cma")


def _obs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    o = rng.uniform(-0.7, 0.7, (n, 7))
    o[:, 4] = rng.random(n) < 0.7
    o[:, 5:7] = rng.random((n, 2))
    return o.astype(np.float32)


def _mlp(k: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=(k, 5)), rng.normal(size=5)), (rng.normal(size=(5, 2)), np.zeros(2))]


# ------------------------------------------------------------------ policy files
def test_policy_file_round_trip_keeps_the_actions(tmp_path: Path) -> None:
    k = features(_obs(1), P, "geometric").shape[1]
    pol = MLPPolicy(P, "defender", _mlp(k), np.zeros(k), np.full(k, 2.0))
    path = save_policy_file(tmp_path / "m.npz", {"kind": "mlp", "role": "defender"}, pol.arrays())
    back = load_policy_file(path, P, "defender")
    obs = _obs(50)
    np.testing.assert_array_equal(back.act(obs), pol.act(obs))
    with pytest.raises(ValueError, match="defender policy, not a attacker"):
        load_policy_file(path, P, "attacker")


def test_policy_file_with_a_pickle_is_refused_without_running_it(tmp_path: Path) -> None:
    ran = tmp_path / "ran"

    class Evil:
        def __reduce__(self) -> tuple[Any, ...]:
            return (Path.touch, (ran,))

    bad = tmp_path / "evil.npz"
    meta = json.dumps({"format": "cone-env-policy", "version": 1, "kind": "mlp",
                       "role": "defender"})
    np.savez(bad, meta=np.array(meta), W0=np.array([Evil()], dtype=object))
    with pytest.raises(ValueError, match="not a readable cone-env policy file"):
        make_policy(str(bad), "defender", P)
    assert not ran.exists()


@pytest.mark.parametrize(
    ("meta", "arrays", "message"),
    [
        ({"format": "other", "version": 1}, {}, "format 'cone-env-policy' missing"),
        ({"format": "cone-env-policy", "version": 2}, {}, "version 2"),
        ({"format": "cone-env-policy", "version": 1}, {"W0": np.array([np.nan])}, "not finite"),
    ],
)
def test_policy_file_errors_name_the_problem(
    tmp_path: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray], message: str
) -> None:
    path = tmp_path / "m.npz"
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match=message):
        read_policy_file(path)
    with pytest.raises(ValueError, match="not found"):
        read_policy_file(tmp_path / "missing.npz")


def test_obs6_features_ignore_the_attackers_remaining_column() -> None:
    obs = _obs(10)
    other = obs.copy()
    other[:, 6] = 0.123
    for fs in ("obs6", "geometric"):
        np.testing.assert_array_equal(features(obs, P, fs), features(other, P, fs))
    with pytest.raises(ValueError, match="feature_set"):
        features(obs, P, "all")


# -------------------------------------------------------------------- imitation
def test_mlp_export_matches_the_torch_network() -> None:
    k = features(_obs(1), P, "geometric").shape[1]
    net = imitate.build_net(k, [16, 8])
    mean, std = np.linspace(0, 1, k), np.linspace(1, 2, k)
    pol = imitate.to_policy(net, mean, std, P, "defender", "geometric", False)
    obs = _obs(64)
    x = torch.from_numpy(((features(obs, P, "geometric") - mean) / std).astype(np.float32))
    np.testing.assert_allclose(pol.act(obs), net(x).detach().numpy(), rtol=1e-5, atol=1e-5)


def test_command_loss_fits_direction_and_full_speed() -> None:
    label = torch.tensor([[1.0, 0.0], [0.0, 0.5], [0.0, 0.0]])
    exact = torch.tensor([[1.05, 0.0], [0.0, 0.5], [0.0, 0.0]])
    assert float(imitate.command_loss(exact, label)) < 1e-10
    # a full-speed label fitted at speed 1 still costs (so pursuit is not shrunk)
    assert float(imitate.command_loss(label, label)) > 1e-4
    # the wrong direction at the right speed costs 2 per row (1 - cos(pi))
    flipped = torch.tensor([[-1.05, 0.0]])
    assert float(imitate.command_loss(flipped, label[:1])) == pytest.approx(2.0)


def test_closed_loop_labeller_plays_its_own_games_alike() -> None:
    kw = {"trials": 3, "attackers": 15, "seed": 4}
    open_loop = evaluate(AnalyticDefender(P), "analytic", P, **kw)
    closed = evaluate(AnalyticDefender(P, closed_loop=True), "analytic", P, **kw)
    np.testing.assert_array_equal(open_loop.outcomes, closed.outcomes)


@pytest.fixture(scope="module")
def dagger_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("dagger")
    run = imitate.main([
        "--rounds", "2", "--n-envs", "8", "--steps-per-round", "60", "--hidden", "8", "8",
        "--epochs-first", "1", "--epochs", "1", "--batch", "64", "--eval-trials", "2",
        "--eval-attackers", "3", "--train-attackers", "2", "--out", str(out),
    ])  # fmt: skip
    return out, run


def test_dagger_run_writes_a_policy_file_cone_eval_reads(
    dagger_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    out, run = dagger_run
    assert run["rounds"] == 2
    rows = (out / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("round,beta,samples")
    # round 1 adds the states the mixture visited to round 0's
    assert int(rows[2].split(",")[2]) == 2 * int(rows[1].split(",")[2])
    pol = make_policy(str(out / "model.npz"), "defender", P)
    assert isinstance(pol, MLPPolicy) and pol.feature_set == "memory"
    assert pol.act(_obs(4)).shape == (4, 2)
    with pytest.raises(ValueError, match="--beta"):
        imitate.main(["--beta", "2", "--out", str(tmp_path)])


def test_memory_features_remember_the_engagement_start() -> None:
    from cone_env.baselines.policy_file import Featurizer

    f = Featurizer(P, "memory")
    f.reset(1)
    o = np.zeros((1, 7), dtype=np.float32)
    o[0, :5] = [0.1, 0.0, 0.9, 0.0, 1.0]  # t = 0: a new engagement, far apart
    f(o)
    o2 = o.copy()
    o2[0, :2], o2[0, 5] = [0.2, 0.05], 0.1
    m = f(o2)[0, -7:]
    np.testing.assert_allclose(m[:3], [0.1, 0.0, 0.0], atol=1e-7)  # start kept, not sensed
    o3 = o2.copy()
    o3[0, :2] = [0.9 - 0.5 / P.r_out, 0.0]  # within rho_a of the attacker
    o3[0, 5] = 0.2
    m = f(o3)[0, -7:]
    assert m[2] == 1.0 and m[3] == pytest.approx(o3[0, 0])
    o4 = o3.copy()
    o4[0, 0], o4[0, 5] = 0.5, 0.3  # later steps keep the first sensing's positions
    assert f(o4)[0, -4] == pytest.approx(o3[0, 0])


def test_finetune_starts_from_the_imitation_policy_and_warms_the_critic(
    dagger_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    finetune = _script("finetune")
    start = make_policy(str(dagger_run[0] / "model.npz"), "defender", P)
    out = tmp_path / "ft"
    args = finetune.make_parser().parse_args([
        "--init-from", str(dagger_run[0] / "model.npz"), "--timesteps", "256",
        "--n-envs", "4", "--warmup-steps", "10000", "--eval-freq", "100000",
        "--eval-trials", "2", "--eval-attackers", "2", "--train-attackers", "2",
        "--hp", "n_steps=64", "--hp", "batch_size=64", "--out", str(out),
    ])  # fmt: skip
    args.hp = [("n_steps", 64), ("batch_size", 64)]
    ft = finetune.FineTune(args, [])
    ft.train()
    assert ft.model is not None
    assert ft.model.n_steps == 64  # --hp is honoured
    # the warm-up froze the actor: it still plays the start's commands exactly
    obs = _obs(16)
    start.reset(16)
    mine = finetune.export(ft.model.policy, start, P)
    np.testing.assert_allclose(mine.act(obs), start.act(obs), rtol=1e-5, atol=1e-5)
    assert (out / "model.npz").is_file()


# ------------------------------------------------------------------- parametric
def test_intercept_defender_is_stateless_and_idle_without_an_attacker() -> None:
    pol = InterceptDefender(P)
    obs = _obs(30)
    a = pol.act(obs)
    np.testing.assert_array_equal(pol.act(obs[::-1])[::-1], a)
    idle = obs[:, 4] < 0.5
    assert idle.any() and not a[idle].any()
    assert (np.linalg.norm(a, axis=1) <= 1.0 + 1e-12).all()


def test_intercept_defender_at_its_start_captures_most() -> None:
    res = evaluate(InterceptDefender(P), "analytic", P, trials=4, attackers=25, seed=1)
    # the hand-written probe of docs/training.md (about 71%); a broken law captures ~0
    assert res.summary()[0] > 50.0


def test_scored_attacker_at_zero_picks_the_papers_capture_point() -> None:
    pol = ScoredAttacker(P)
    rng = np.random.default_rng(2)
    ang = rng.uniform(-0.8, 0.8, 20) * P.phi
    r = np.full(20, P.ac_radius)
    c = (P.r0 + r)[:, None] * np.stack((np.cos(ang), np.sin(ang)), 1)
    mine = pol._capture_points(c, r, np.linalg.norm(c, axis=1))
    _, best = capture_point(P, c, r)
    # a sampled argmin: never below the refined minimum, and close to it
    got = capture_probability(P, mine)
    assert (got >= best - 1e-9).all() and (got - best < 0.02).all()


def test_make_parametric_checks_family_role_and_theta() -> None:
    with pytest.raises(ValueError, match="family must be one of"):
        make_parametric("nope", P, "defender", [])
    with pytest.raises(ValueError, match="plays defender, not attacker"):
        make_parametric("intercept", P, "attacker", InterceptDefender.x0)
    with pytest.raises(ValueError, match="5 finite numbers"):
        make_parametric("intercept", P, "defender", [1.0, np.nan, 0, 0, 0])


def test_cma_search_writes_a_parametric_policy_file(tmp_path: Path) -> None:
    out = tmp_path / "cma"
    run = search_cma.main([
        "--role", "attacker", "--family", "scored", "--generations", "1", "--popsize", "3",
        "--trials", "2", "--attackers", "3", "--check-trials", "2", "--out", str(out),
    ])  # fmt: skip
    assert run["evaluations"] == 3 and len(run["theta"]) == 4
    pol = make_policy(str(out / "model.npz"), "attacker", P)
    assert isinstance(pol, ScoredAttacker)
    np.testing.assert_array_equal(pol.theta, run["theta"])
    with pytest.raises(ValueError, match="plays defender, not attacker"):
        search_cma.main(["--role", "attacker", "--family", "intercept", "--out", str(out)])


# ---------------------------------------------------------------- learned names
@pytest.mark.parametrize("role", ["defender", "attacker"])
def test_learned_resolves_from_any_directory(tmp_path: Path, role: str) -> None:
    assert learned_model_path(role).is_file()
    view = "Attacker" if role == "defender" else "Defender"  # the learned one is the opponent
    code = (
        "import gymnasium as gym, cone_env;"
        "from cone_env.registry import make_policy; from cone_env.params import GameParams;"
        f"e = gym.make('cone_env/{view}-v0', opponent='learned', num_attackers=2);"
        "e.reset(seed=0); e.step(e.action_space.sample());"
        f"p = make_policy('learned', {role!r}, GameParams()); print(type(p).__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() in {"MLPPolicy", "InterceptDefender", "ScoredAttacker", "SB3Policy"}


# ------------------------------------------------ the capture radius and the breach race
# The geometry of the CMA-ES best response to the paper's attacker (docs/training.md): the
# defender parked 0.52 inside the target, first sensed at distance 0.96.
_XA, _XD = np.array([[6.245, -1.551]]), np.array([[5.312, -1.33]])


def _decide(att: Any) -> int:
    att.reset(1)
    att._decide(np.array([0]), _XA, _XD, np.array([0]), np.array([178.0]))
    return int(att.mode[0])


def test_paper_attacker_breaches_a_race_it_wins_by_less_than_the_capture_radius() -> None:
    from cone_env.agents.attacker import BREACH, CAPTURE, AnalyticAttacker

    assert _decide(AnalyticAttacker(P)) == BREACH
    # the margin of the race to its breach point is below the capture radius
    goal = AnalyticAttacker(P)
    goal.reset(1)
    goal._decide(np.array([0]), _XA, _XD, np.array([0]), np.array([178.0]))
    g = goal.goal[0]
    margin = np.linalg.norm(g - _XD[0]) - np.linalg.norm(g - _XA[0]) / P.nu
    assert 0.0 < margin < P.capture_radius
    assert _decide(AnalyticAttacker(P, capture_aware=True)) == CAPTURE
    assert make_policy("analytic-aware", "attacker", P).name == "analytic-aware"


def test_parked_defender_exploits_only_the_paper_attacker() -> None:
    theta = [6.28659, 0.14512, 1.42941, -0.1777, -0.00909]
    kw = {"trials": 2, "attackers": 30, "seed": 3}
    paper = evaluate(InterceptDefender(P, theta=theta), "analytic", P, **kw).summary()[0]
    aware = evaluate(InterceptDefender(P, theta=theta), "analytic-aware", P, **kw).summary()[0]
    assert paper > 90.0 and aware < 85.0
    # against the analytic defender (tangent ACs) the two attackers play alike
    a = evaluate("analytic", "analytic", P, **kw).outcomes
    b = evaluate("analytic", "analytic-aware", P, **kw).outcomes
    np.testing.assert_array_equal(a, b)


def test_phase_diagnostics_split_every_engagement() -> None:
    from cone_env.diagnostics import PHASES, phase_diagnostics, phase_row

    res = evaluate("pure-pursuit", "analytic", P, trials=2, attackers=20, seed=0)
    ph = phase_diagnostics(res)
    shares = ph["never_sensed"] + ph["sensed_breach"] + ph["sensed_evade"] + ph["sensed_capture"]
    assert shares == pytest.approx(1.0)
    captured = res.counts["captures"] / res.outcomes.size
    assert captured == pytest.approx(ph["sensed_capture"] * (1.0 - ph["capture_lost"]))
    assert phase_row(res) == [ph[k] for k in PHASES]
    blind = evaluate("analytic", "radial", P, trials=1, attackers=2, seed=0)
    assert phase_row(blind) == [""] * len(PHASES)
    with pytest.raises(ValueError, match="decision"):
        phase_diagnostics(blind)


def test_challenger_table_pairs_each_challenger_with_its_reference(tmp_path: Path) -> None:
    report = _script("challengers")
    out = report.main(["--trials", "2", "--attackers", "3", "--workers", "1", "--no-docs",
                       "--json", str(tmp_path / "c.json")])
    rows = {(r["defender"], r["attacker"]): r for r in out["rows"]}
    base = np.array(rows[("analytic", "analytic")]["per_trial_capture_pct"])
    for (d, a), r in rows.items():
        ref = report._reference(d, a)
        if ref is None:
            assert "exploitability" not in r
            continue
        role, pair = ref
        mine = np.array(r["per_trial_capture_pct"])
        other = np.array(rows[pair]["per_trial_capture_pct"])
        diff = mine - other if role == "defender" else other - mine
        assert r["exploitability"] == pytest.approx(diff.mean())
    # every committed model of the table loads and plays
    assert len(rows) == len(report.ROWS)
    assert base.shape == (2,)
    doc = tmp_path / "d.md"
    doc.write_text(f"a\n{report.START}\nold\n{report.END}\nb\n")
    assert report.put_between_markers(doc, "new")
    assert doc.read_text() == f"a\n{report.START}\nnew\n{report.END}\nb\n"
    assert not report.put_between_markers(tmp_path / "c.json", "x")
