"""The documentation site (docs/): it builds with Sphinx with no warning, so every internal
link and reference resolves, and every how-to's worked example runs as its page says."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HOWTOS = ROOT / "docs" / "howto"
#: The worked example of each how-to page (the others in examples/ are what they use).
EXAMPLES = {
    "fault-script.md": "fault_script.py",
    "nodes.md": "replace_node.py",
    "dbc.md": "another_dbc.py",
    "estimator.md": "diagnose_own.py",
    "live.md": "follow_live.py",
    "dask.md": "dask_matrix.py",
}


def test_every_how_to_has_a_worked_example_it_shows():
    assert sorted(p.name for p in HOWTOS.glob("*.md")) == sorted(EXAMPLES)
    for page, example in EXAMPLES.items():
        text = (HOWTOS / page).read_text()
        assert f"examples/{example}" in text, page
        assert (HOWTOS / "examples" / example).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("page", sorted(EXAMPLES))
def test_the_worked_example_of_a_how_to_runs(page, tmp_path):
    example = HOWTOS / "examples" / EXAMPLES[page]
    done = subprocess.run(
        [sys.executable, str(example), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def commands(page: Path) -> list[str]:
    """The ``.venv/bin/rbs`` lines of a page's shell blocks."""
    text = page.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    return [
        line.strip() for b in blocks for line in b.splitlines() if line.startswith(".venv/bin/rbs")
    ]


@pytest.mark.slow
def test_the_getting_started_commands_run_as_written(tmp_path):
    lines = commands(ROOT / "docs" / "getting-started.md")
    assert len(lines) >= 6
    for line in lines:
        argv = [sys.executable, "-m", "cosim.cli", *shlex.split(line)[1:]]
        done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert done.returncode == 0, f"{line}: {done.stderr[-2000:]}"
    assert (tmp_path / "runs" / "f7.png").is_file()


@pytest.mark.slow
def test_the_site_builds_with_no_warning(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(ROOT / "docs"), str(tmp_path / "html")],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-5000:]
    for page in ("index", "getting-started", "reproducing", "api", "howto/fault-script"):
        assert (tmp_path / "html" / f"{page}.html").is_file()


def test_a_method_of_your_own_that_is_not_there_is_one_line(tmp_path):
    from cosim.errors import ConfigError
    from studies.report import own

    bad = tmp_path / "bad.py"
    bad.write_text("x = 1\n")
    for spec, says in [
        (f"{tmp_path}/none.py:f", f"--methods {tmp_path}/none.py:f: no such file"),
        (f"{bad}:f", f"--methods {bad}:f: {bad} has no 'f'"),
        (f"{bad}:x", "not a scikit-learn estimator (fit, predict)"),
        ("no_such_module_here:f", "cannot import no_such_module_here"),
    ]:
        with pytest.raises(ConfigError, match=re.escape(says)):
            own(spec, None)
    example = HOWTOS / "examples" / "own_estimator.py"
    assert type(own(f"{example}:centroids", None)).__name__ == "Pipeline"
