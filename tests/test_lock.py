"""The checked-in locks agree with ``pyproject.toml``: every dependency it names (the
runtime's, the ``research`` and ``dev`` extras') is pinned in the lock that installs it,
at a version its range allows, with hashes; the runtime lock and the dev lock pin the
same versions. A change to ``pyproject.toml`` without ``make lock`` fails here."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[1]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def read_lock(path: Path) -> dict[str, tuple[Version, int]]:
    """Each pinned package of a pip-compile lock: its version and how many hashes."""
    pins: dict[str, tuple[Version, int]] = {}
    name = ""
    for line in path.read_text().splitlines():
        if match := PIN.match(line):
            name = canonicalize_name(match[1])
            assert name not in pins, f"{path.name} pins {name} twice"
            pins[name] = (Version(match[2]), 0)
        elif line.strip().startswith("--hash=sha256:") and name:
            version, hashes = pins[name]
            pins[name] = (version, hashes + 1)
        elif line and not line.startswith((" ", "#")):
            raise AssertionError(f"{path.name}: not a pinned requirement: {line!r}")
    return pins


def requirements(group: str) -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = (
        project["dependencies"] if group == "runtime" else project["optional-dependencies"][group]
    )
    return [Requirement(r) for r in names]


RUNTIME = read_lock(ROOT / "requirements.lock")
DEV = read_lock(ROOT / "requirements-dev.lock")


@pytest.mark.parametrize(
    ("group", "lock"),
    [("runtime", RUNTIME), ("runtime", DEV), ("research", DEV), ("dev", DEV)],
)
def test_every_dependency_is_pinned_within_its_range(
    group: str, lock: dict[str, tuple[Version, int]]
) -> None:
    for req in requirements(group):
        if req.marker is not None and not req.marker.evaluate():
            continue
        name = canonicalize_name(req.name)
        assert name != "plba-console", "an extra names the project itself: the lock would too"
        assert name in lock, f"{req} is not in the lock: run `make lock`"
        version, _ = lock[name]
        # 2.13.0+cpu is the CPU build of torch==2.13.0 (a local version label)
        assert req.specifier.contains(version, prereleases=True) or (
            req.specifier.contains(Version(version.public))
        ), f"the lock pins {name}=={version}, outside {req}: run `make lock`"


def test_every_pin_has_a_hash_and_the_two_locks_agree() -> None:
    for lock in (RUNTIME, DEV):
        assert all(hashes for _, hashes in lock.values())
    differ = {n: (v, DEV[n][0]) for n, (v, _) in RUNTIME.items() if DEV.get(n, (v,))[0] != v}
    assert differ == {}, "the runtime and dev locks pin different versions: run `make lock`"
    assert set(RUNTIME) <= set(DEV)


def test_torch_is_the_cpu_build() -> None:
    """An unpinned or plain torch pulls a CUDA build of several GB."""
    for lock in (RUNTIME, DEV):
        assert lock["torch"][0].local == "cpu"
