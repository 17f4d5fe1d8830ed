"""The README's smoke run of every stage, as typed (a file of its own: pytest-xdist places whole
files, and beside the interrupt tests this ~2-minute test left one worker busy alone)."""

from __future__ import annotations

from conftest import REPO, run_stage


def test_readme_smoke_run_as_typed(tmp_path):
    """The README's 5-minute smoke run, line by line in a scratch folder: every stage succeeds
    and the report page is written. In the default set (~2 min): in the slow set it missed a
    report stage that stopped on the smoke run's one short cell."""
    import shlex

    readme = (REPO / "README.md").read_text()
    block = readme.split("A smoke run of every stage", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    lines = [line.split("   #")[0].strip() for line in block.strip().splitlines()]
    assert len(lines) == 8 and all(line.startswith("lcew-") for line in lines)
    for line in lines:
        words = shlex.split(line)
        done = run_stage(words[0].removeprefix("lcew-"), *words[1:], cwd=tmp_path, timeout=900)
        assert done.returncode == 0, (line, done.stderr[-2000:])
    assert (tmp_path / "reports" / "index.html").exists()
    assert (tmp_path / "reports" / "table3" / "table3.md").read_text().count("in 1 min") == 1
