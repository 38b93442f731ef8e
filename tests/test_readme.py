"""The README stays true: its quick-start commands are the ones CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quick_start_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start.*?```sh\n(.*?)```", text, re.S)
    assert block, "README has no Quick start shell block"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_readme_has_two_quick_start_commands_and_ci_runs_both():
    commands = quick_start_commands()
    assert len(commands) == 2
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    for command in commands:
        assert command in ci, f".ci/run does not run the README command: {command}"
    assert "pytest" in commands[1]


def readme_block(heading: str, after: str) -> list[str]:
    """The lines of the first shell block after ``after`` in the README section ``heading``."""
    text = (ROOT / "README.md").read_text()
    block = re.search(rf"{re.escape(heading)}.*?{re.escape(after)}.*?```sh\n(.*?)```", text, re.S)
    assert block, f"README has no shell block after '{after}'"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_the_image_installs_the_project_with_the_readme_command():
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text().splitlines()
    installs = [line.removeprefix("RUN ") for line in dockerfile if "pip install" in line]
    assert installs == readme_block("## Quick start", "Without the tests")
    assert "pip install ." in installs[0]


def test_the_documentation_names_the_compose_files_that_exist():
    pages = [p for p in (ROOT / "docs").rglob("*.md") if not any(s[0] == "_" for s in p.parts)]
    text = "".join(p.read_text() for p in [ROOT / "README.md", *pages])
    named = set(re.findall(r"-f (docker/\S+\.yaml)", text))
    assert named == {
        "docker/compose.yaml",
        "docker/compose.vcan.yaml",
        "docker/compose.silkit.yaml",
    }
    assert all((ROOT / name).exists() for name in named)


def test_ci_builds_the_documentation_with_the_readmes_command():
    command = readme_block("## Documentation", "Build it")[0]
    assert "sphinx -W" in command
    assert command in (ROOT / ".ci" / "run").read_text().splitlines()
