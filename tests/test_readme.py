"""The README's code examples run as written (real-data paths pointed at $EPIRAY_GDXRAY)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_names_the_two_setup_commands():
    text = README.read_text()
    assert "make demo" in text and "make test" in text


def test_geometry_example_runs(c0001_path, tmp_path, monkeypatch):
    code = python_blocks()[0].replace("/path/to/gdxray/C0001", str(c0001_path))
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["curve"].shape == (100, 2)
    assert namespace["d"][0, 0] < 3.0  # the ground-truth match of frame 5
    assert namespace["residuals"].max() < 3.0


def test_simulation_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = python_blocks()[1].replace("n_frames=12", "n_frames=2")
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["image"].shape == (572, 768)
    assert (tmp_path / "sim_wheel" / "ManipulatorPosition.txt").is_file()


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to -."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_readme_and_docs_links_resolve():
    root = README.parent
    for page in [README, *sorted((root / "docs").glob("*.md"))]:
        text = page.read_text()
        anchors = {_anchor(h) for h in re.findall(r"^#+ (.*)$", text, flags=re.M)}
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if target.startswith(("http://", "https://")):
                continue
            path, _, anchor = target.partition("#")
            if path:
                assert (page.parent / path).exists(), f"{page.name}: no file {path}"
            else:
                assert anchor in anchors, f"{page.name}: no heading for #{anchor}"
