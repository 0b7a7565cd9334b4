"""Every `linkfab` example command of README.md runs, in a copy of the repository's
designs, and does what its text says: the exit code it states (0 unless a trailing
`# exit N`) and every file it names written and readable."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINKFAB = str(Path(sys.executable).with_name("linkfab"))


def examples() -> list[str]:
    """The `linkfab …` lines of README's ```sh blocks (synopses are ```text blocks)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```sh\n(.*?)^```", text, flags=re.M | re.S)
    return [line.strip() for b in blocks for line in b.splitlines()
            if line.strip().startswith("linkfab ")]


def test_readme_has_an_example_of_every_command():
    cmds = {shlex.split(e)[1] for e in examples()}
    assert cmds >= {"simulate", "animate", "layers", "check", "build", "edit", "coupon", "sweep", "synthesize"}


# what each example's text promises, beyond its exit code and files
PROMISES = {
    "simulate": lambda out, files: "cycle: complete" in out and "stride 58.75 mm" in out,
    "animate": lambda out, files: "coloured by layer" in out,
    "edit": lambda out, files: "all goals met" in out,
    "check": lambda out, files: json.loads(files[0].read_text())["ok"] is True,
}


@pytest.mark.parametrize("line", examples())
def test_readme_example(readme_repo, linkfab_cli, line):
    code = 0
    if "#" in line:
        line, comment = line.split("#", 1)
        code = int(re.search(r"exit (\d+)", comment).group(1))
    args = shlex.split(line)
    repo = readme_repo
    r = linkfab_cli(line.strip())  # run once per test run: tests of its outputs share it
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr
    named = [args[i + 1] for i, a in enumerate(args[:-1])
             if a in ("-o", "--json", "--csv", "--plot", "--html")]
    files = [repo / f for f in named]
    for f in files:
        assert f.exists(), f
        if f.is_dir():  # a build folder, or a batch root of build folders
            reports = list(f.glob("report.json")) + list(f.glob("*/report.json"))
            assert reports and all(json.loads(p.read_text())["files"] for p in reports)
        elif f.suffix == ".json":
            json.loads(f.read_text())
        elif f.suffix == ".html":
            text = f.read_text(encoding="utf-8")
            assert text.startswith("<!DOCTYPE html>") and "</html>" in text
        elif f.suffix == ".png":
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        elif f.suffix == ".toml":
            import linkfab

            assert linkfab.simulate(linkfab.load(f)).complete
        else:
            assert f.stat().st_size > 0
    promise = PROMISES.get(args[1])
    if promise and code == 0:
        assert promise(r.stdout, [f for f in files if f.suffix == ".json"] or files)
