"""Make tests/ importable (the independent reference solver lives in tests/reference.py),
and compute the expensive results once per test run."""

import contextlib
import fcntl
import functools
import hashlib
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parents[1]
LINKFAB = str(Path(sys.executable).with_name("linkfab"))

import linkfab  # noqa: E402
from linkfab.errors import LayeringError  # noqa: E402


@functools.cache
def _bundled(path: Path):
    lk = linkfab.load(path)
    m = linkfab.simulate(lk)
    try:
        lay = linkfab.assign_layers(lk, m)
    except LayeringError as e:
        lay = e
    return lk, m, lay


@pytest.fixture(scope="session")
def bundled_layering():
    """(linkage, motion, Layering or the LayeringError) of a design file, computed once per
    test run: the strandbeest's layering takes about 10 s, and several tests need it."""

    def get(path) -> tuple:
        lk, m, lay = _bundled(Path(path).resolve())
        if isinstance(lay, LayeringError):
            raise lay
        return lk, m, lay

    return get



# -- results shared by the xdist workers of one run ---------------------------------------------


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive flock on `path`, held by one worker process at a time."""
    with open(path, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _shared_root(request, tmp_path_factory) -> Path:
    """A folder common to every xdist worker of this run (the parent of the workers' own
    base folders, as pytest-xdist documents), or this process's base folder without xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if hasattr(request.config, "workerinput") else base


@pytest.fixture(scope="session")
def readme_repo(request, tmp_path_factory) -> Path:
    """A copy of the repository's designs and test fixtures with an empty out/, where
    README's commands run (shared by the workers: made once per run)."""
    root = _shared_root(request, tmp_path_factory)
    d = root / "readme-repo"
    with _locked(root / "readme-repo.lock"):
        if not (d / ".ready").exists():
            shutil.rmtree(d, ignore_errors=True)
            shutil.copytree(ROOT / "designs", d / "designs")
            shutil.copytree(ROOT / "tests" / "fixtures", d / "tests" / "fixtures")
            (d / "out").mkdir()
            (d / ".runs").mkdir()
            (d / ".ready").touch()
    return d


@pytest.fixture(scope="session")
def linkfab_cli(readme_repo):
    """Run a `linkfab …` command line in `readme_repo` as a user would (the console
    script, in a subprocess), once per test run whichever worker asks first: README's
    examples and the tests of what they build share one run of each command.
    Returns subprocess.CompletedProcess-like (returncode, stdout, stderr)."""

    def run(line: str, timeout: float = 300) -> subprocess.CompletedProcess:
        key = hashlib.sha256(line.encode()).hexdigest()[:16]
        done = readme_repo / ".runs" / f"{key}.json"
        with _locked(readme_repo / ".runs" / f"{key}.lock"):
            if not done.exists():
                r = subprocess.run([LINKFAB, *shlex.split(line)[1:]], cwd=readme_repo,
                                   capture_output=True, text=True, timeout=timeout)
                done.write_text(json.dumps([r.returncode, r.stdout, r.stderr]))
        rc, out, err = json.loads(done.read_text())
        return subprocess.CompletedProcess(shlex.split(line), rc, out, err)

    return run
