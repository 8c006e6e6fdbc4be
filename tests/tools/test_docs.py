"""The documentation site builds without warnings, and the code examples of the docs run.

Examples are the ```python blocks of README.md and docs/*.md. Each runs in a fresh namespace, in a temporary folder
that holds the files the examples name. Blocks that train for a long time, or continue a session the page only
sketches, are listed in NOT_EXECUTED with the reason: a new block runs unless it is listed there.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

#: {page: {text in the block: why it is not executed}}
NOT_EXECUTED = {
    "README.md": {"model.learn(100_000)": "trains DEX for 100k steps (20-30 minutes)"},
    "docs/dex.md": {
        "model.learn(100_000, progress_bar=True)": "trains DEX for 100k steps",
        'model.load_replay_buffer("ckpt_buffer.pkl")': "continues a checkpointed run the page sketches",
    },
    "docs/deployment.md": {
        "export_policy(model,": "needs a trained model",
        "ort.InferenceSession": "needs the exported policy.onnx and live observations",
    },
    "docs/benchmark.md": {"lockstep.train(": "trains eight DEX runs for 100k steps (hours on a CPU)"},
    "docs/prodex.md": {"model.learn(100_000)": "trains ProDEX for 100k steps (30-50 minutes)"},
    "docs/demos.md": {"models.append(model.learn(4000))": "trains two models for 4000 steps (about 4 minutes)"},
    "docs/surrol.md": {
        "SurRoL/": "needs SurRoL, installed from its repository",
        "train_env = make_vec_env": "continues the block before it, on SurRoL",
    },
}

_BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


def _examples() -> list[tuple[str, int, str]]:
    pages = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    return [
        (str(page.relative_to(ROOT)), i, code)
        for page in pages
        for i, code in enumerate(_BLOCK.findall(page.read_text(encoding="utf-8")))
    ]


EXAMPLES = _examples()


def test_site_builds_without_warnings(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(tmp_path / "html")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    html = tmp_path / "html"
    for page in ("index.html", "demos.html", "api/demos.html", "api/dex.html"):
        assert (html / page).is_file(), page
    assert "from_minari" in (html / "api" / "demos.html").read_text(encoding="utf-8")
    assert (html / "images" / "record_teleop.png").is_file()


def test_every_not_executed_entry_names_a_block():
    """A stale entry would silently stop covering a block that changed."""
    for page, entries in NOT_EXECUTED.items():
        blocks = [code for name, _, code in EXAMPLES if name == page]
        for text in entries:
            assert any(text in code for code in blocks), f"{page}: no python block contains {text!r}"


@pytest.fixture(scope="module")
def example_files(tmp_path_factory) -> Path:
    """A folder with the files the examples name: a SurRoL-style file, a robomimic-style file."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "demos"))
    from test_demos import _surrol_style_file
    from test_hdf5 import write_goal_file

    from sb3_dex.demos import collect_demonstrations

    folder = tmp_path_factory.mktemp("examples")
    pick = collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False)
    _surrol_style_file(folder / "data_NeedlePick-v0_random_100.npz", pick)
    reach = collect_demonstrations("NeedleReach-v0", 2, progress_bar=False)
    write_goal_file(folder / "reach_robomimic.hdf5", reach, robomimic_names=True)
    return folder


@pytest.fixture
def example_folder(request, monkeypatch) -> Path:
    """The examples' working folder (made only for the examples that run), with a Minari root inside."""
    folder = request.getfixturevalue("example_files")
    monkeypatch.chdir(folder)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder / "minari"))
    return folder


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize(("page", "index", "code"), EXAMPLES, ids=[f"{p}:{i}" for p, i, _ in EXAMPLES])
def test_example_runs(page, index, code, request):
    reasons = [why for text, why in NOT_EXECUTED.get(page, {}).items() if text in code]
    if reasons:
        pytest.skip(f"not executed: {reasons[0]}")
    example_folder = request.getfixturevalue("example_folder")
    exec(compile(code, f"{page} (python block {index})", "exec"), {"__name__": "__docs_example__"})
    assert os.getcwd() == str(example_folder)
