"""The documentation: the site builds strict, its code runs, a browser shows it.

* ``mkdocs build --strict`` of the whole site (every warning an error: a broken link, a
  docstring mkdocstrings cannot render, a missing snippet) into a temporary folder.
* Every ```` ```python ```` block of README.md and of docs/**/*.md runs as a test, each
  on its own (a fresh namespace, a temporary working directory). A block opts out only
  with ``<!-- no-test: REASON -->`` on the line before it, and the reason is required.
* The built front page and environment card, served on 127.0.0.1 and opened in headless
  Chromium (Debian's, ``/usr/bin/chromium``, driven by playwright): the screenshot is
  not blank (many distinct colours) and every ``<img>`` has loaded (``naturalWidth >
  0``). ``DOCS_SCREENSHOT_DIR=docs`` also saves the card's screenshot as
  ``docs/env_card.png``.
* The pages that list names (policies, parameters, the gallery) against the code, and
  ``CITATION.cff``'s version against ``cone_env.__version__``.
"""

from __future__ import annotations

import dataclasses
import functools
import http.server
import io
import math
import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import cone_env

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

# a screenshot of the site's pages of text alone (its 404 page) has about 250 distinct
# colours; with the pictures, tables and code of the front page and the card, thousands
MIN_COLOURS = 1000

# ------------------------------------------------------------------ the code blocks
NO_TEST = re.compile(r"<!--\s*no-test:(?P<reason>.*?)-->")
FENCE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`\n]*)$")


@dataclasses.dataclass(frozen=True)
class Block:
    path: Path
    index: int  # among the file's python blocks
    line: int  # of the opening fence, 1-based
    code: str
    skip_reason: str | None

    @property
    def id(self) -> str:
        return f"{_rel(self.path)}:{self.index}"


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def python_blocks(path: Path) -> list[Block]:
    """The ```` ```python ```` blocks of a Markdown file, in order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, info = m["fence"], m["info"].strip()
        start = i
        i += 1
        body: list[str] = []
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        i += 1  # the closing fence
        if info.split(" ", 1)[0].strip("{}.").lower() not in ("python", "py"):
            continue
        before = next((ln for ln in reversed(lines[:start]) if ln.strip()), "")
        marker = NO_TEST.search(before)
        reason = marker["reason"].strip() if marker else None
        if marker and not reason:
            raise ValueError(f"{path}:{start + 1}: <!-- no-test: --> needs a reason")
        indent = len(m["indent"])
        code = "\n".join(ln[indent:] if ln[:indent].isspace() else ln for ln in body)
        blocks.append(Block(path, len(blocks), start + 1, code + "\n", reason))
    return blocks


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(p for p in DOCS.rglob("*.md") if "hooks" not in p.parts)]


BLOCKS = [b for f in doc_files() for b in python_blocks(f)]


def test_the_block_collector(tmp_path: Path) -> None:
    text = (
        "intro\n\n```python\nx = 1\n```\n\n<!-- no-test: trains for minutes -->\n"
        '```python title="t.py"\ny = 2\n```\n\n```sh\nls\n```\n  ```py\n  z = 3\n  ```\n'
    )
    path = tmp_path / "example.md"
    path.write_text(text, encoding="utf-8")
    got = python_blocks(path)
    assert [(b.code, b.skip_reason) for b in got] == [
        ("x = 1\n", None),
        ("y = 2\n", "trains for minutes"),
        ("z = 3\n", None),
    ]
    assert len(BLOCKS) >= 10  # the pages' examples were found at all
    assert any(b.path.name == "README.md" for b in BLOCKS)


@pytest.mark.parametrize("block", BLOCKS, ids=[b.id for b in BLOCKS])
def test_code_block_runs(block: Block, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if block.skip_reason is not None:
        pytest.skip(f"<!-- no-test --> {block.skip_reason}")
    monkeypatch.chdir(tmp_path)
    code = compile(block.code, f"{_rel(block.path)}:{block.line}", "exec")
    exec(code, {"__name__": "__docs__"})


# ---------------------------------------------------------------- the strict build
@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site, built with ``mkdocs build --strict`` (what ``make docs`` runs)."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f",
         str(ROOT / "mkdocs.yml"), "-d", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def test_site_builds_strict(site: Path) -> None:
    for page in (
        "index",
        "environment",
        "gymnasium",
        "rules",
        "policies",
        "gallery",
        "cli",
        "training",
        "theory",
        "performance",
        "reliability",
        "citing",
        "paper/REPORT",
    ):
        assert (site / f"{page}.html").is_file(), page
    # the API reference is generated from the docstrings, agents/ and baselines/ included
    api = {p.stem: p.read_text(encoding="utf-8") for p in (site / "api").glob("*.html")}
    assert 'id="cone_env.params.GameParams"' in api["params"]
    assert 'id="cone_env.agents.AnalyticDefender"' in api["agents"]
    assert 'id="cone_env.baselines.policy_file.load_policy_file"' in api["baselines"]
    assert "Observation of each agent" in api["pz_env"]  # the docstring set at run time
    assert "<table>" in api["pz_env"] and "====" not in api["pz_env"]  # reST table converted
    assert ":class:" not in "".join(api.values())  # reST roles converted
    # the command line's help is generated, every subcommand
    cli = (site / "cli.html").read_text(encoding="utf-8")
    for sub in ("run", "bounds", "abstract", "paper", "render", "convert"):
        assert f"usage: cone-eval {sub}" in cli, sub
    # the snippets: CITATION.cff and CHANGELOG.md on the citing page
    citing = (site / "citing.html").read_text(encoding="utf-8")
    assert "cff-version" in citing and "Unreleased" in citing
    for gif in (DOCS / "gallery").glob("*.gif"):
        assert (site / "gallery" / gif.name).is_file()


# ------------------------------------------------------------------ the browser
@pytest.fixture(scope="module")
def server(site: Path) -> Iterator[str]:
    """The built site on http://127.0.0.1:PORT/ for the duration of the module."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(site))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=10)


def distinct_colours(png: bytes) -> int:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    packed = (
        (img[..., 0].astype(np.uint32) << 16) | (img[..., 1].astype(np.uint32) << 8) | img[..., 2]
    )
    return len(np.unique(packed))


@pytest.mark.parametrize(
    ("page", "heading", "min_images"),
    [("index.html", "cone-env", 1), ("environment.html", "Cone Defense", 1)],
)
def test_page_renders_in_chromium(
    server: str, page: str, heading: str, min_images: int, tmp_path: Path
) -> None:
    from playwright.sync_api import sync_playwright

    assert CHROMIUM.is_file(), "no Chromium: `make setup` installs it (apt-get install chromium)"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            tab = browser.new_page(viewport={"width": 1280, "height": 1200})
            errors: list[str] = []
            tab.on("pageerror", lambda e: errors.append(str(e)))
            response = tab.goto(server + page, wait_until="load")
            assert response is not None and response.ok
            tab.wait_for_function(
                "Array.from(document.images).every(i => i.complete)", timeout=15_000
            )
            images = tab.evaluate(
                "Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])"
            )
            assert len(images) >= min_images
            broken = [src for src, width in images if not width]
            assert not broken, f"images that did not load on {page}: {broken}"
            assert heading in tab.inner_text("h1")
            assert not errors, errors
            shot = tab.screenshot(full_page=True)
            (tmp_path / page.replace(".html", ".png")).write_bytes(shot)
            assert distinct_colours(shot) > MIN_COLOURS  # not a blank page
            if page == "environment.html" and os.environ.get("DOCS_SCREENSHOT_DIR"):
                out = Path(os.environ["DOCS_SCREENSHOT_DIR"]) / "env_card.png"
                out.write_bytes(tab.screenshot(full_page=False))
        finally:
            browser.close()


def test_committed_screenshot_of_the_card() -> None:
    from PIL import Image

    shot = DOCS / "env_card.png"
    with Image.open(shot) as img:
        assert img.size == (1280, 1200)
    assert distinct_colours(shot.read_bytes()) > MIN_COLOURS


# ------------------------------------------------------ pages against the code
def _page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def test_policies_page_lists_every_name_and_committed_model() -> None:
    from cone_env.registry import POLICY_NAMES, committed_models

    text = _page("policies.md")
    for name in [*POLICY_NAMES, *committed_models()]:
        assert f"| `{name}` |" in text, name


def test_rules_page_lists_every_parameter_with_its_default() -> None:
    text = _page("rules.md")
    for f in dataclasses.fields(cone_env.GameParams):
        assert re.search(rf"^\| `{f.name}` \| {re.escape(str(f.default))} \|", text, re.M), f.name
    assert math.isclose(cone_env.GameParams().phi, math.pi / 3)


def test_gallery_is_the_scripts_output_and_small() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import gallery
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    text = _page("gallery.md")
    for stem, *_ in gallery.PAIRINGS:
        gif = DOCS / "gallery" / f"{stem}.gif"
        assert gif.is_file(), f"{gif} missing: python scripts/gallery.py"
        assert gif.stat().st_size < 600_000, f"{gif} is too large for the site"
        assert f"gallery/{stem}.gif" in text
    cmd = gallery.render_command(
        "analytic", "analytic", Path("x.gif"), attackers=3, seed=0, size=320, max_frames=150
    )
    assert cmd[1:4] == ["-m", "cone_env.cli", "render"]


def test_citation_carries_the_package_version() -> None:
    import yaml

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0"
    assert str(cff["version"]) == cone_env.__version__
    (paper,) = cff["references"]
    assert paper["title"] == "Multi-Attacker Single-Defender Target Defense in Conical Environments"
    assert [a["family-names"] for a in paper["authors"]] == ["Pourghorban", "Maity"]
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "## [Unreleased]" in changelog
    assert f"## [{cone_env.__version__}]" in changelog


def test_make_docs_target_builds_strict_into_site() -> None:
    make = (ROOT / "Makefile").read_text(encoding="utf-8")
    target = re.search(r"^docs:.*\n((?:\t.*\n)+)", make, re.M)
    assert target is not None, "Makefile has no docs target"
    assert "mkdocs build --strict" in target[1]
    assert "site/" in (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    if shutil.which("git"):  # the built site is never committed
        tracked = subprocess.run(
            ["git", "ls-files", "site"], cwd=ROOT, capture_output=True, text=True, check=False
        ).stdout
        assert not tracked.strip()
