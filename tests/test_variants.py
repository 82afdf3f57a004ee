"""The game options of the paper's future work (docs/variants.md): arrival times, entry
angles, several attackers on the field, a defender with a sensing radius."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import cone_env
from cone_env.arrivals import arrival_steps, entry_angles
from cone_env.core import BatchGame, Event, trial_seeds
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.policy import Focus

with warnings.catch_warnings():
    # (PettingZoo's test module imports its deprecated creation API: see test_pz_env.py)
    warnings.filterwarnings(
        "ignore", message="The old environment creation API", category=DeprecationWarning
    )
    from pettingzoo.test import api_test, parallel_api_test

COMBOS = {
    "periodic": dict(arrival_times="periodic", period=3.0),
    "poisson": dict(arrival_times="poisson", arrival_rate=0.3),
    "waves": dict(max_active=2, arrivals_at_once=2),
    "rho_d": dict(rho_d=9.0),
    "vonmises": dict(entry_angle="vonmises", entry_mean=0.3, entry_concentration=3.0),
    "histogram": dict(entry_angle="histogram", entry_weights=(0.0, 1.0, 3.0)),
    "all": dict(arrival_times="periodic", period=2.0, max_active=3, rho_d=10.0),
}


def _random_steps(game: BatchGame, rng: np.random.Generator, steps: int) -> list:
    out = []
    m, b = game.max_active, game.batch_size
    for _ in range(steps):
        res = game.step(rng.uniform(-1, 1, (b, 2)), rng.uniform(-1, 1, (m * b, 2)))
        out.append((res.event.copy(), game.pos.copy(), game.slot_active.copy()))
    return out


@pytest.mark.parametrize("name", sorted(COMBOS))
def test_pettingzoo_api_for_each_option(name: str) -> None:
    kw = {"num_attackers": 6, **COMBOS[name]}
    with warnings.catch_warnings():
        # (several slots: the defender's observation is wider than an attacker's, which
        # api_test reports as a warning, not an error)
        warnings.filterwarnings("ignore", message=".*different (observation space sizes|shapes)")
        # ("defender" is not "<descriptor>_<number>": a style hint, see test_pz_env.py)
        warnings.filterwarnings("ignore", message="We recommend agents to be named")
        api_test(cone_env.env(**kw), num_cycles=200)
        parallel_api_test(cone_env.parallel_env(**kw), num_cycles=200)


@pytest.mark.parametrize("name", sorted(COMBOS))
def test_same_seed_same_episode(name: str) -> None:
    p = GameParams(num_attackers=5, **COMBOS[name])
    runs = []
    for _ in range(2):
        g = BatchGame(p, 3)
        g.reset(trial_seeds(4, 3))
        runs.append(_random_steps(g, np.random.default_rng(1), 300))
    for a, b in zip(*runs, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_default_options_are_the_papers_game() -> None:
    p = GameParams()
    assert p.is_paper_game
    g = BatchGame(p, 2)
    g.reset([1, 2])
    # the paper's entry angles: one uniform draw from the game's generator
    np.testing.assert_array_equal(
        g.arrivals[0], np.random.default_rng(1).uniform(-p.phi, p.phi, p.num_attackers)
    )
    assert (g.arrival_steps == -1).all()
    od, oa = g.observe()
    assert od.shape == (2, 7) and oa.shape == (2, 7)
    assert cone_env.parallel_env().possible_agents == ["defender", "attacker"]


def test_periodic_arrivals_keep_the_period_whatever_the_engagements_do() -> None:
    # slots enough for every attacker: each arrives on its own step k * period / dt
    p = GameParams(num_attackers=6, arrival_times="periodic", period=2.5, max_active=6)
    g = BatchGame(p, 1)
    g.reset([3])
    seen_at: dict[int, int] = {}
    rng = np.random.default_rng(0)
    for _ in range(2000):
        for j in range(int(g.spawned[0])):
            seen_at.setdefault(j, int(g.steps[0]))
        if g.done[0]:
            break
        g.step(rng.uniform(-1, 1, (1, 2)), rng.uniform(-1, 1, (6, 2)))
    assert sorted(seen_at) == list(range(6))
    for j, step in seen_at.items():
        assert step == math.ceil(j * 2.5 / p.dt - 1e-9)


def test_periodic_arrivals_wait_for_a_free_slot() -> None:
    p = GameParams(num_attackers=4, arrival_times="periodic", period=0.5, max_active=1)
    g = BatchGame(p, 1)
    g.reset([0])
    rng = np.random.default_rng(0)
    for _ in range(3000):
        assert int(g.slot_active[:, 0].sum()) <= 1
        # the attackers due that found the slot taken have not entered yet
        due = int(np.count_nonzero(g.arrival_steps[0] <= g.steps[0]))
        assert g.spawned[0] <= due
        if g.done[0]:
            break
        g.step(np.zeros((1, 2)), rng.uniform(-1, 1, (1, 2)))
    assert g.done[0] and g.counts[0].sum() == 4


def test_poisson_gaps_have_the_rate() -> None:
    p = GameParams(num_attackers=4001, arrival_times="poisson", arrival_rate=0.4)
    steps = arrival_steps(p, np.random.default_rng(5))
    gaps = np.diff(steps) * p.dt
    assert steps[0] == 0
    # exponential gaps (rounded up to the step): mean 1/rate within 4 standard errors
    assert abs(gaps.mean() - 1 / 0.4) < 4 * (1 / 0.4) / math.sqrt(gaps.size) + p.dt


def test_waves_arrive_together_and_at_most_max_active_are_on_the_field() -> None:
    p = GameParams(num_attackers=9, max_active=3, arrivals_at_once=3)
    g = BatchGame(p, 4)
    g.reset(trial_seeds(2, 4))
    assert (g.slot_active.sum(axis=0) == 3).all()  # the first wave, together
    rng = np.random.default_rng(2)
    while not g.done.all():
        before = g.spawned.copy()
        g.step(rng.uniform(-1, 1, (4, 2)), rng.uniform(-1, 1, (12, 2)))
        grown = g.spawned - before
        # sequential waves: a new wave only onto an empty field, all three at once
        assert set(grown.tolist()) <= {0, 3}
        assert (g.slot_active.sum(axis=0) <= 3).all()
    assert (g.counts.sum(axis=1) == 9).all() and (g.engagement == 9).all()


def test_each_engagement_ends_on_its_own_with_its_reward() -> None:
    # two attackers, one radial into the target, one parked: only the first ends
    p = GameParams(num_attackers=4, max_active=2, arrivals_at_once=2)
    env = cone_env.parallel_env(params=p)
    obs, _ = env.reset(seed=3)
    assert env.agents == ["defender", "attacker_0", "attacker_1"]
    first_event = None
    for _ in range(400):
        xa = obs["attacker_0"][0:2] * p.r_out
        act = {"defender": np.zeros(2), "attacker_0": -xa / np.linalg.norm(xa),
               "attacker_1": np.zeros(2)}
        obs, _rew, _term, _trunc, infos = env.step(act)
        if infos["attacker_0"]["event"]:
            first_event = infos
            break
    assert first_event is not None
    assert first_event["attacker_0"]["event"] == Event.BREACH
    assert first_event["attacker_1"]["event"] == Event.NONE
    assert obs["attacker_1"][7] == 1.0 and obs["attacker_0"][7] == 0.0


def test_a_capture_rewards_the_defender_and_the_captured_slot_only() -> None:
    p = GameParams(num_attackers=2, max_active=2, arrivals_at_once=2, capture_radius=0.5)
    env = cone_env.parallel_env(params=p)
    obs, _ = env.reset(seed=8)
    for _ in range(2000):
        xd = obs["defender"][0:2] * p.r_out
        xa = obs["defender"][2:4] * p.r_out  # chase slot 0
        d = xa - xd
        act = {"defender": d / max(np.linalg.norm(d), 1e-9), "attacker_0": np.zeros(2),
               "attacker_1": np.zeros(2)}
        obs, rew, _term, _trunc, infos = env.step(act)
        if rew["defender"]:
            assert rew == {"defender": 1.0, "attacker_0": -1.0, "attacker_1": 0.0}
            assert infos["attacker_0"]["event"] == Event.CAPTURE
            return
    raise AssertionError("no capture")


def test_vonmises_entry_angles_match_their_truncated_density() -> None:
    from scipy import stats

    p = GameParams(num_attackers=20000, entry_angle="vonmises", entry_mean=0.4,
                   entry_concentration=2.5)
    th = entry_angles(p, np.random.default_rng(7))
    assert (np.abs(th) <= p.phi).all()
    edges = np.linspace(-p.phi, p.phi, 11)
    cdf = stats.vonmises.cdf(edges, 2.5, loc=0.4)
    expected = np.diff(cdf) / (cdf[-1] - cdf[0]) * th.size
    observed = np.histogram(th, edges)[0]
    chi2 = ((observed - expected) ** 2 / expected).sum()
    assert chi2 < stats.chi2.ppf(0.999, 9), (observed, expected)


def test_histogram_entry_angles_follow_their_weights() -> None:
    w = (1.0, 0.0, 2.0, 5.0)
    p = GameParams(num_attackers=16000, entry_angle="histogram", entry_weights=w)
    th = entry_angles(p, np.random.default_rng(3))
    counts = np.histogram(th, np.linspace(-p.phi, p.phi, 5))[0]
    assert counts[1] == 0
    np.testing.assert_allclose(counts / th.size, np.array(w) / sum(w), atol=0.015)


def test_the_defender_sees_an_attacker_only_within_rho_d() -> None:
    p = GameParams(num_attackers=3, rho_d=7.0, max_active=2, arrivals_at_once=2)
    g = BatchGame(p, 5)
    g.reset(trial_seeds(9, 5))
    rng = np.random.default_rng(4)
    n_seen = n_unseen = 0
    for _ in range(600):
        od, _ = g.observe()
        for q in range(2):
            d = np.linalg.norm(g.pos[0] - g.pos[1 + q], axis=1)
            block = od[:, 2 + 4 * q : 6 + 4 * q]
            unseen = ~g.slot_active[q] | (d > p.rho_d)
            # an unseen attacker is exactly +0.0: nothing of it, not even a sign
            assert (block[unseen] == 0).all() and not np.signbit(block[unseen]).any()
            assert (block[~unseen, 2] == 1).all()
            n_seen += int((~unseen).sum())
            n_unseen += int((unseen & g.slot_active[q]).sum())
        if g.done.all():
            break
        g.step(rng.uniform(-1, 1, (5, 2)), np.tile([[-1.0, 0.0]], (10, 1)))
    assert n_seen and n_unseen


@pytest.mark.parametrize("name", sorted(COMBOS))
def test_no_attacker_learns_of_an_unsensed_defender(name: str) -> None:
    # every slot's view is the same whatever the defender does while none senses it
    p = GameParams(num_attackers=6, **COMBOS[name])
    views = []
    for side in (+1.0, -1.0):
        env = cone_env.parallel_env(params=p)
        obs, infos = env.reset(seed=21)
        view = [[(obs[a].tobytes(), infos[a]) for a in env.agents if a != "defender"]]
        for _ in range(150):
            game = env.game
            d = np.linalg.norm(game.pos[1:, 0] - game.pos[0, 0], axis=1)
            assert (d[game.slot_active[:, 0]] > p.rho_a).all()  # never sensed
            # the defender wanders near the centre, on opposite sides; attackers wait
            act = {a: np.zeros(2) for a in env.agents}
            act["defender"] = np.array([0.0, 0.3 * side])
            obs, rew, _term, _trunc, infos = env.step(act)
            view.append([(obs[a].tobytes(), rew[a], infos[a]) for a in env.agents
                         if a != "defender"])
        views.append(view)
        assert abs(env.game.pos[0, 0, 1]) > 1.0  # the defenders really were apart
    assert views[0] == views[1]


def test_focus_keeps_its_target_until_its_engagement_ends() -> None:
    f = Focus(2)
    # slot 0 nearer the target centre than slot 1: the most urgent
    obs = np.array([[0, 0, 0.5, 0, 1, 0.1, 0.2, 0.9, 1, 0.1, 1.0]], dtype=np.float32)
    out = f(obs)
    assert f.target[0] == 0 and f.changed[0]
    np.testing.assert_array_equal(out[0], np.float32([0, 0, 0.5, 0, 1, 0.1, 1.0]))
    # slot 1 comes nearer: the target is kept while its engagement goes on
    obs[0, 6:10] = [0.1, 0.1, 1, 0.2]
    obs[0, 5] = 0.2
    f(obs)
    assert f.target[0] == 0 and not f.changed[0]
    # slot 0's engagement ends: the next most urgent is taken
    obs[0, 2:6] = 0
    out = f(obs)
    assert f.target[0] == 1 and f.changed[0]
    assert out[0, 5] == np.float32(0.2)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        (dict(max_active=0), "max_active"),
        (dict(max_active=2, arrivals_at_once=3), "arrivals_at_once"),
        (dict(rho_d=-1.0), "rho_d"),
        (dict(rho_d=math.nan), "rho_d"),
        (dict(period=0.0), "period"),
        (dict(arrival_rate=-2.0), "arrival_rate"),
        (dict(arrival_times="bursty"), "arrival_times"),
        (dict(entry_angle="gauss"), "entry_angle"),
        (dict(entry_weights=(1.0,)), "entry_weights"),
        (dict(entry_angle="histogram", entry_weights=(0.0, 0.0)), "entry_weights"),
        (dict(entry_angle="histogram", entry_weights=(1.0, math.inf)), "entry_weights"),
        (dict(entry_mean=2.0), "entry_mean"),
        (dict(entry_concentration=-1.0), "entry_concentration"),
    ],
)
def test_bad_options_name_the_field(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GameParams(**kw)


def test_an_attacker_learner_needs_one_slot() -> None:
    from cone_env.gym_env import AttackerEnv

    with pytest.raises(ValueError, match="max_active"):
        AttackerEnv(max_active=2)


@pytest.mark.parametrize("name", ["periodic", "waves", "rho_d", "all"])
def test_evaluate_counts_every_engagement(name: str) -> None:
    p = GameParams(num_attackers=6, **COMBOS[name])
    res = evaluate("pure-pursuit", "analytic", p, trials=3, seed=0)
    assert (res.outcomes > 0).all()  # every engagement recorded once, none left empty
    assert sum(res.counts.values()) == 18
    again = evaluate("pure-pursuit", "analytic", p, trials=3, seed=0, workers=2)
    np.testing.assert_array_equal(res.outcomes, again.outcomes)


def test_cli_flags_set_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from cone_env.cli import main

    rc = main(["run", "--defender", "pure-pursuit", "--trials", "2", "--attackers", "4",
               "--arrival-times", "poisson", "--arrival-rate", "0.5", "--max-active", "2",
               "--arrivals-at-once", "2", "--rho-d", "11", "--entry-angle", "histogram",
               "--entry-weights", "1,0,2", "--json", "-", "-q"])
    out = capsys.readouterr().out
    assert rc == 0
    p = GameParams.from_dict(json.loads(out)["params"])
    assert p == GameParams(num_attackers=4, arrival_times="poisson", arrival_rate=0.5,
                           max_active=2, arrivals_at_once=2, rho_d=11.0,
                           entry_angle="histogram", entry_weights=(1.0, 0.0, 2.0))
    rc = main(["run", "--trials", "2", "--attackers", "3", "--rho-d", "-1", "-q"])
    assert rc == 2 and "rho-d" in capsys.readouterr().err
    rc = main(["run", "--trials", "2", "--attackers", "3", "--max-active", "2",
               "--arrivals-at-once", "3", "-q"])
    assert rc == 2 and "arrivals_at_once" in capsys.readouterr().err


def test_render_draws_every_attacker_on_the_field() -> None:
    pytest.importorskip("pygame")
    from cone_env.render import _ATT

    counts = []
    for m in (1, 3):
        env = cone_env.parallel_env(render_mode="rgb_array", num_attackers=3, max_active=m,
                                    arrivals_at_once=m)
        env.reset(seed=1)
        frame = env.render()
        counts.append(int(np.all(frame == np.array(_ATT, dtype=np.uint8), axis=-1).sum()))
        env.close()
    # three attacker discs against one (smoothscaled: their edges blend, hence not 3x)
    assert counts[1] > 2 * counts[0] > 0


def test_the_abstract_algorithm_draws_the_games_entry_angles() -> None:
    from cone_env.theory import abstract_monte_carlo

    p = GameParams(num_attackers=30)
    narrow = p.replace(entry_angle="vonmises", entry_concentration=50.0)
    a = abstract_monte_carlo(narrow, n_trials=20, n_arrivals=30, seed=1).mean
    b = abstract_monte_carlo(p, n_trials=20, n_arrivals=30, seed=1).mean
    # arrivals concentrated on the axis: captured more often than uniform ones (from the
    # capture points the defender sits at, theta_max(r) covers the axis best)
    assert a > b


def test_the_analytic_defender_waits_at_the_centre_and_captures_every_spaced_arrival() -> None:
    # periodic arrivals far apart: between them the defender returns to the target centre,
    # from which Assumption 2 makes every capture certain (docs/variants.md)
    p = GameParams(num_attackers=12, arrival_times="periodic", period=30.0)
    res = evaluate("analytic", "analytic", p, trials=4, seed=3)
    assert res.counts["captures"] == 48
    # the paper's sequential arrivals give no such time: some breach
    assert evaluate("analytic", "analytic", p.replace(arrival_times="sequential"),
                    trials=4, seed=3).counts["breaches"] > 0


def test_the_analytic_defender_pursues_a_target_first_seen_mid_course() -> None:
    from cone_env.agents.defender import PURSUE, AnalyticDefender

    p = GameParams(num_attackers=2, rho_d=10.0)
    d = AnalyticDefender(p)
    d.reset(1)
    # the attacker seen for the first time 40 steps into its engagement
    t = 40 * p.dt / p.max_engagement_time
    obs = np.array([[0.0, 0.0, 9.0 / p.r_out, 0.0, 1.0, t, 1.0]], dtype=np.float32)
    u = d.act(obs)
    assert d.phase[0] == PURSUE and d.log_t_pursuit[0, 0] == pytest.approx(40 * p.dt)
    assert u[0, 0] > 0.9  # toward it, along the axis
    # an attacker at its arrival is planned as in the paper, not pursued at once
    d.reset(1)
    obs[0, 2], obs[0, 5] = 1.0, 0.0
    d.act(obs)
    assert d.phase[0] != PURSUE and d.plans == 1


def test_a_sweep_varies_the_options_as_run_plays_them(tmp_path, capsys) -> None:
    import json

    from cone_env.cli import main

    out = tmp_path / "s.jsonl"
    rc = main(["sweep", "--no-ray", "--defender", "pure-pursuit", "--max-active", "1", "3",
               "--arrival-times", "periodic", "--period", "2", "--rho-d", "inf", "11",
               "--trials", "2", "--attackers", "5", "--out", str(out), "-q"])
    assert rc == 0
    lines = [json.loads(t) for t in out.read_text().splitlines()]
    assert len(lines) == 4
    for line in lines:
        cell = line["cell"]["params"]
        p = GameParams(num_attackers=5, arrival_times="periodic", period=2.0,
                       max_active=cell["max_active"],
                       rho_d=math.inf if cell["rho_d"] is None else cell["rho_d"])
        assert GameParams.from_dict(line["params"]) == p
        ref = evaluate("pure-pursuit", "analytic", p, trials=2, seed=0)
        assert line["per_trial_capture_pct"] == ref.per_trial_capture_pct.tolist()
    capsys.readouterr()
    rc = main(["sweep", "--no-ray", "--arrival-times", "bursty", "--out", str(out), "-q"])
    assert rc == 2 and "bursty" in capsys.readouterr().err


def test_the_variants_report_script_writes_its_table_and_figure(tmp_path) -> None:
    import importlib.util
    import json
    from pathlib import Path

    pytest.importorskip("matplotlib")
    path = Path(__file__).resolve().parents[1] / "scripts" / "variants.py"
    spec = importlib.util.spec_from_file_location("variants_script", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    (tmp_path / "variants.md").write_text(f"intro\n{mod.START}\nold\n{mod.END}\noutro\n")
    assert mod.main(["--trials", "2", "--attackers", "2", "--workers", "1",
                     "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "variants.json").read_text())
    n_points = sum(len(v[1]) for v in mod.SWEEPS.values())
    n_trained = sum(len(v[1]) for v in mod.SWEEPS.values() if v[3])
    rows = [r for sw in res["sweeps"].values() for r in sw["rows"]]
    assert len(rows) == n_points * len(mod.DEFENDERS) + n_trained
    text = (tmp_path / "variants.md").read_text()
    assert "old" not in text and text.startswith("intro") and text.endswith("outro\n")
    assert text.count("\n| ") == 2 + n_points
    assert (tmp_path / "variants.png").stat().st_size > 10_000
