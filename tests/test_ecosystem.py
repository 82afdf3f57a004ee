"""The package used from other projects: a non-editable install beside stub ``agents``
and ``baselines`` packages, TorchRL's PettingZoo wrapper, Gymnasium's vector API, the
registered ids' defaults, and model files that cannot run code."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

import cone_env
from cone_env.gym_env import MAX_EPISODE_STEPS, VIEW_ATTACKERS
from cone_env.gym_vector import RoleVectorEnv
from cone_env.params import GameParams
from cone_env.registry import committed_models, make_policy

ROOT = Path(__file__).resolve().parents[1]
IDS = ("cone_env/Defender-v0", "cone_env/Attacker-v0")


# ------------------------------------------------------------- the installed wheel
@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from a copy of the source, installed into a plain folder."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "curves")
    for name in ("cone_env", "agents", "baselines"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", str(src), "-w",
                    str(tmp / "dist")], check=True, capture_output=True, timeout=300)
    (whl,) = (tmp / "dist").glob("cone_env-*.whl")
    site = tmp / "site"
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(whl)],
                   check=True, capture_output=True, timeout=300)
    return site


def test_the_wheel_adds_only_cone_env_at_the_top(wheel_site: Path) -> None:
    (info,) = wheel_site.glob("cone_env-*.dist-info")
    with zipfile.ZipFile(next((wheel_site.parent / "dist").glob("*.whl"))) as zf:
        names = zf.namelist()
        top_level = zf.read(f"{info.name}/top_level.txt").decode().split()
    assert top_level == ["cone_env"]
    assert {n.split("/")[0] for n in names} == {"cone_env", info.name}
    assert "cone_env/agents/defender.py" in names and "cone_env/baselines/sb3.py" in names
    assert "cone_env/baselines/models/learned.json" in names
    # the committed models are policy files; no pickle ships
    assert {Path(n).stem for n in names if n.endswith(".npz")} == set(committed_models())
    assert not [n for n in names if n.endswith((".zip", ".pkl"))]


def test_stub_agents_and_baselines_packages_do_not_shadow_ours(
    wheel_site: Path, tmp_path: Path
) -> None:
    """A user's own ``agents``/``baselines`` packages, first on ``sys.path`` (the
    working directory), leave ``gym.make``, the policies and the CLI working."""
    for name in ("agents", "baselines"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("STUB = True\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(wheel_site)])}
    code = (
        "import agents, baselines, gymnasium as gym, cone_env\n"
        "assert agents.STUB and baselines.STUB\n"
        f"assert cone_env.__file__.startswith({str(wheel_site)!r}), cone_env.__file__\n"
        "e = gym.make('cone_env/Defender-v0', opponent='analytic')\n"
        "e.reset(seed=0); e.step(e.action_space.sample())\n"
        "a = gym.make('cone_env/Attacker-v0', opponent='learned'); a.reset(seed=0)\n"
        "from cone_env.cli import main\n"
        "raise SystemExit(main(['run', '--defender', 'learned', '--attacker', 'analytic',"
        " '--trials', '1', '--attackers', '2', '--quiet']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "capture %" in out.stdout


def test_ids_resolve_in_a_fresh_process_with_the_module_prefix(tmp_path: Path) -> None:
    """A subprocess (e.g. a Ray worker) that has not imported cone_env finds the ids
    with the ``cone_env:`` prefix."""
    code = ("import gymnasium as gym\n"
            "e = gym.make('cone_env:cone_env/Attacker-v0'); e.reset(seed=1)\n"
            "print(e.spec.max_episode_steps)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(MAX_EPISODE_STEPS)]


# ------------------------------------------------------------------------- TorchRL
# TorchRL warns that it tests PettingZoo 1.24.3 only; ours is newer and passes its checks
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")
@pytest.mark.parametrize("parallel", [True, False])
def test_torchrl_pettingzoo_wrapper_passes_check_env_specs(parallel: bool) -> None:
    pytest.importorskip("torchrl")  # in the test extra; skipped only outside the lock
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    pz = cone_env.parallel_env(num_attackers=3) if parallel else cone_env.env(num_attackers=3)
    env = PettingZooWrapper(pz, return_state=False, use_mask=not parallel,
                            categorical_actions=False, seed=0)
    check_env_specs(env, seed=0)
    td = env.rollout(40)
    info = td["next", "defender", "info"]
    assert set(info.keys()) == {"event", "captures", "breaches", "evasions", "timeouts",
                                "engagement"}
    assert (info["event"] >= 0).all() and (info["event"] < len(cone_env.EVENT_NAMES)).all()


def test_every_info_value_is_a_number() -> None:
    env = cone_env.parallel_env(num_attackers=2)
    _, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = set()
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        _, _, _, _, step_infos = env.step(acts)
        for info in (*infos.values(), *step_infos.values()):
            assert all(type(v) is int for v in info.values()), info
            seen.add(info["event"])
        infos = step_infos
    assert seen - {0}  # an engagement ended, with its code


# -------------------------------------------------------------- registration, vector
def test_registered_defaults_end_episodes() -> None:
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == MAX_EPISODE_STEPS
        env = gym.make(env_id)
        assert env.unwrapped.params.num_attackers == VIEW_ATTACKERS
        # explicit parameters win over the view's default
        assert gym.make(env_id, num_attackers=200).unwrapped.params.num_attackers == 200
        assert gym.make(env_id, params=GameParams()).unwrapped.params.num_attackers == 200
    env = gym.make(IDS[0], opponent="analytic")
    env.reset(seed=0)
    steps, done = 0, False
    while not done:  # a random defender's episode ends within the limit
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps, done = steps + 1, term or trunc
    assert steps <= MAX_EPISODE_STEPS


@pytest.mark.parametrize("env_id", IDS)
def test_vector_entry_point_equals_sync_vector_env(env_id: str) -> None:
    """``make_vec(..., "vector_entry_point")`` is the batched core, and plays step for
    step what Gymnasium's own SyncVectorEnv of the single-agent view plays."""
    kw = {"num_attackers": 2, "max_engagement_time": 2.0, "max_episode_steps": 30}
    ours = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    ref = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kw)
    assert isinstance(ours.unwrapped, RoleVectorEnv)
    assert ours.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    assert ours.single_observation_space == ref.single_observation_space
    o1, i1 = ours.reset(seed=5)
    o2, i2 = ref.reset(seed=5)
    assert data_equivalence((o1, i1), (o2, i2), exact=True)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(150):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        r1, r2 = ours.step(a), ref.step(a)
        assert ours.observation_space.contains(r1[0])
        assert data_equivalence(r1, r2, exact=True), (r1, r2)
        ended += int(np.sum(r1[2] | r1[3]))
    assert ended >= 3  # both terminations and truncations were compared
    o1, _ = ours.reset(seed=[1, None, 2])
    o2, _ = ref.reset(seed=[1, None, 2])
    assert data_equivalence(o1[[0, 2]], o2[[0, 2]], exact=True)


def test_vector_env_rejects_bad_input() -> None:
    env = RoleVectorEnv(2, "defender", num_attackers=2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((2, 2)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs"):
        RoleVectorEnv(0)


# ------------------------------------------------------------ models that run no code
def _malicious_zip(path: Path, marker: Path) -> None:
    """An SB3-looking zip whose ``data`` holds a pickle that appends to ``marker``."""

    class Payload:
        def __reduce__(self) -> tuple:
            return (os.system, (f"echo ran >> {marker}",))

    blob = base64.b64encode(pickle.dumps(Payload())).decode()
    data = {"policy_class": {":type:": "<class 'abc.ABCMeta'>", ":serialized:": blob},
            "clip_range": {":type:": "<class 'function'>", ":serialized:": blob}}
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps(data))
        zf.writestr("policy.pth", b"")


def test_a_malicious_zip_runs_nothing_unless_trusted(tmp_path: Path) -> None:
    evil, marker = tmp_path / "evil.zip", tmp_path / "ran.txt"
    _malicious_zip(evil, marker)
    p = GameParams(num_attackers=2)
    with pytest.raises(ValueError, match="unpickled on load"):
        make_policy(str(evil), "defender", p)
    with pytest.raises(ValueError, match="trusted=True"):
        gym.make(IDS[1], opponent=str(evil))
    cli = [sys.executable, "-m", "cone_env.cli", "run", "--defender", str(evil),
           "--trials", "1", "--attackers", "1"]
    out = subprocess.run(cli, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "--trust-model" in out.stderr
    assert "Traceback" not in out.stderr
    assert not marker.exists()
    # the file is a real threat: trusted, SB3 runs the payload (once: one algorithm)
    pytest.importorskip("stable_baselines3")
    with pytest.raises(ValueError, match="SB3 PPO model"):
        make_policy(str(evil), "defender", p, trusted=True)
    assert marker.read_text().split() == ["ran"] * 2  # its two pickled fields, one load


def test_algorithm_is_read_from_the_zip_without_unpickling() -> None:
    from cone_env.baselines.sb3 import algorithm_of

    assert algorithm_of({"cone_env_meta": {"algo": "sac"}}) == "SAC"
    assert algorithm_of({"clip_range": 1, "n_steps": 2}) == "PPO"
    assert algorithm_of({"n_steps": 2}) == "A2C"
    assert algorithm_of({"target_entropy": 1}) == "SAC"
    assert algorithm_of({"policy_delay": 2}) == "TD3"
    assert algorithm_of({"policy_delay": 1}) == "DDPG"
    with pytest.raises(ValueError, match="cannot tell"):
        algorithm_of({})


@pytest.mark.parametrize("name", sorted(committed_models()))
def test_committed_models_load_by_name_from_anywhere(
    name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    role = "defender" if name.startswith("defender") else "attacker"
    pol = make_policy(name, role, GameParams())
    obs = np.zeros((1, 7), np.float32)
    obs[0, :2], obs[0, 2:4], obs[0, 4] = (0.5, 0.1), (0.9, 0.2), 1.0
    pol.reset(1)
    assert np.isfinite(pol.act(obs)).all()


# ------------------------------------------------------------- missing extras in the CLI
@pytest.mark.parametrize(
    ("missing", "argv", "extra"),
    [
        ("matplotlib", ["run", "--trials", "1", "--attackers", "1", "--plot", "{tmp}/p.png"],
         "render"),
        ("pygame", ["render", "--attackers", "1", "--out", "{tmp}/e.gif"], "render"),
        ("imageio", ["render", "--attackers", "1", "--out", "{tmp}/e.gif"], "render"),
        ("stable_baselines3", ["convert", "{tmp}/m.zip", "{tmp}/m.npz", "--role", "defender",
                               "--trust-model"], "train"),
    ],
)
def test_a_missing_extra_is_one_line_and_exit_2(
    tmp_path: Path, missing: str, argv: list[str], extra: str
) -> None:
    """Each optional package blocked (``sys.modules[name] = None``, what an install
    without it looks like to ``import``): one line naming the extra, exit status 2."""
    with zipfile.ZipFile(tmp_path / "m.zip", "w") as zf:
        zf.writestr("data", json.dumps({"clip_range": 0.2}))
    args = [a.format(tmp=tmp_path) for a in argv]
    code = (f"import sys; sys.modules[{missing!r}] = None\n"
            "from cone_env.cli import main\n"
            f"raise SystemExit(main({[*args, '--quiet'] if args[0] != 'convert' else args!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "SDL_VIDEODRIVER": "dummy"})
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert f'cone-env[{extra}]' in lines[0]
    assert not list(tmp_path.glob("p.*")) and not (tmp_path / "e.gif").exists()


@pytest.mark.parametrize("space", [gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(4)])
def test_an_sb3_model_with_other_actions_is_refused(space: gym.Space) -> None:
    from types import SimpleNamespace

    from cone_env.baselines.sb3 import SB3Policy

    model = SimpleNamespace(observation_space=gym.spaces.Box(-1, 1, (7,)), action_space=space)
    with pytest.raises(ValueError, match=r"Box\(-1, 1, \(2,\)\)"):
        SB3Policy(model, GameParams(), "defender", "m.zip")
