"""docker-compose.yml and the Dockerfile are checked by parsing them (no Docker engine runs
here): the console's service, the shared memory and the stop its Ray executor needs, and an
image installed from the checked-in lock."""

from __future__ import annotations

import itertools
import json
import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[2]
GIB = 1024**3
COMMAND = ["python", "-m", "app"]
TORCH_CPU_INDEX = "https://download.pytorch.org/whl/cpu"
DOCKER_DEFAULT_GRACE_S = 10.0
"""What ``docker stop`` waits before its SIGKILL when the service names no grace period."""
MEASURED_SHUTDOWN_S = 4.1
"""The longest SIGTERM-to-exit measured of ``python -m app`` on the Ray executor, its
sessions paused and Ray stopped: 3.0 s with 2 running sessions (without views), 3.0 s
with 8 and 4.1 s with 24 (with views), on a 2-core machine running another test suite
meanwhile (tests/app/test_sigterm.py prints its own)."""
GRACE_MARGIN = 5.0
"""How many times the measured shutdown the grace period must be (a loaded machine, a
larger study)."""


def _compose() -> dict[str, Any]:
    compose: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    return compose


def _service() -> dict[str, Any]:
    service: dict[str, Any] = _compose()["services"]["console"]
    return service


def compose_bytes(value: str | int) -> int:
    """A compose byte value (``shm_size``: ``2gb``, ``512m``, ``1073741824``) in bytes;
    its units are powers of 1024."""
    if isinstance(value, int):
        return value
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([bkmg]?)b?\s*", str(value).lower())
    if match is None:
        raise ValueError(f"not a compose byte value: {value!r}")
    number, unit = match.groups()
    return int(float(number) * 1024 ** "bkmg".index(unit or "b"))


def compose_seconds(value: str | int | float) -> float:
    """A compose duration (``stop_grace_period``: ``30s``, ``1m30s``, ``1h``) in seconds."""
    if isinstance(value, int | float):
        return float(value)
    units = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
    parts = re.findall(r"(\d+(?:\.\d+)?)(us|ms|s|m|h)", str(value).strip())
    if not parts or "".join(n + u for n, u in parts) != str(value).strip():
        raise ValueError(f"not a compose duration: {value!r}")
    return sum(float(number) * units[unit] for number, unit in parts)


def dockerfile_instructions(text: str) -> list[tuple[str, str]]:
    """The Dockerfile's instructions, each ``(KEYWORD, arguments)``, continued lines joined
    and comments dropped."""
    instructions: list[tuple[str, str]] = []
    current = ""
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if stripped.endswith("\\"):
            current += stripped[:-1].rstrip() + " "
            continue
        keyword, _, arguments = (current + stripped).partition(" ")
        instructions.append((keyword.upper(), arguments.strip()))
        current = ""
    assert not current, "the Dockerfile ends in a continued line"
    return instructions


def _instructions() -> list[tuple[str, str]]:
    return dockerfile_instructions((ROOT / "Dockerfile").read_text())


def pip_installs(instructions: list[tuple[str, str]]) -> list[list[str]]:
    """The arguments of every ``pip install`` the Dockerfile's ``RUN`` lines make."""
    installs: list[list[str]] = []
    for keyword, arguments in instructions:
        if keyword != "RUN":
            continue
        for command in re.split(r"&&|;|\|\|", arguments):
            words = shlex.split(command)
            if words[:3] in (["python", "-m", "pip"], ["python3", "-m", "pip"]):
                words = words[2:]
            if words[:2] == ["pip", "install"]:
                installs.append(words[2:])
    return installs


def _requirement_files(arguments: list[str]) -> list[str]:
    files = [b for a, b in itertools.pairwise(arguments) if a in ("-r", "--requirement")]
    return files + [a.split("=", 1)[1] for a in arguments if a.startswith("--requirement=")]


# --- the parsers -----------------------------------------------------------------------


def test_the_parsers_read_compose_and_dockerfile_values() -> None:
    assert compose_bytes("2gb") == compose_bytes("2g") == 2 * GIB
    assert compose_bytes("512m") == 512 * 1024**2 and compose_bytes(1024) == 1024
    assert compose_seconds("30s") == 30.0 and compose_seconds("1m30s") == 90.0
    assert compose_seconds("1h") == 3600.0 and compose_seconds("500ms") == 0.5
    for bad in ("2 parsecs", "s30"):
        with pytest.raises(ValueError):
            compose_seconds(bad)
    with pytest.raises(ValueError):
        compose_bytes("lots")
    parsed = dockerfile_instructions("FROM x\n# note\nRUN pip install \\\n    -r a.lock && ls\n")
    assert parsed == [("FROM", "x"), ("RUN", "pip install -r a.lock && ls")]
    assert pip_installs(parsed) == [["-r", "a.lock"]]


# --- the service -----------------------------------------------------------------------


def test_compose_file_declares_the_console_service() -> None:
    compose = _compose()
    service = compose["services"]["console"]
    assert service["command"] == COMMAND  # one worker (docs/architecture.md §4)
    assert any(str(p).endswith(":8000") for p in service["ports"])
    volume, target = service["volumes"][0].split(":")
    assert volume in compose["volumes"] and target.endswith("/var")
    assert "PLBA_ADMIN_TOKEN" in service["environment"]
    assert "${PLBA_ADMIN_TOKEN" in service["environment"]["PLBA_ADMIN_TOKEN"]
    assert "/api/health" in " ".join(service["healthcheck"]["test"])
    assert (ROOT / service["build"]["dockerfile"]).exists()


def test_the_sessions_run_on_a_local_ray_with_the_shared_memory_it_needs() -> None:
    service = _service()
    environment = service["environment"]
    assert environment.get("PLBA_EXECUTOR", "ray") == "ray"
    assert not environment.get("PLBA_RAY_ADDRESS"), "a local Ray, started by the console"
    shm = compose_bytes(service["shm_size"])
    assert shm >= GIB, f"shm_size is {shm} bytes: Ray's object store lives in /dev/shm"
    # The object store goes to /dev/shm only if it fits: its cap must leave room there.
    store = int(environment["RAY_DEFAULT_OBJECT_STORE_MAX_MEMORY_BYTES"])
    assert 0 < store <= 0.9 * shm


def test_docker_stop_lets_the_console_pause_its_sessions_and_stop_ray() -> None:
    service = _service()
    assert service["stop_signal"] == "SIGTERM"
    grace = compose_seconds(service["stop_grace_period"])
    assert grace >= GRACE_MARGIN * MEASURED_SHUTDOWN_S, grace
    assert grace > DOCKER_DEFAULT_GRACE_S
    assert service["init"] is True, "an init hands SIGTERM to the console and reaps Ray's"
    text = (ROOT / "docker-compose.yml").read_text()
    assert "app.services.ray_sessions" in text, "its comments say where the sessions run"
    assert "thread" not in text.lower(), "sessions run in Ray actors, not threads"


# --- the image -------------------------------------------------------------------------


def test_the_image_installs_the_runtime_from_the_lock_with_hashes() -> None:
    instructions = _instructions()
    assert any(k == "COPY" and "requirements.lock" in a.split()[:-1] for k, a in instructions), (
        "the lock is copied into the image"
    )
    installs = pip_installs(instructions)
    from_lock = [a for a in installs if "requirements.lock" in _requirement_files(a)]
    assert len(from_lock) == 1, installs
    (locked,) = from_lock
    assert "--require-hashes" in locked and "--no-cache-dir" in locked
    # The lock's torch is PyTorch's CPU build, on its own index (not on PyPI).
    assert TORCH_CPU_INDEX in locked or f"--extra-index-url={TORCH_CPU_INDEX}" in locked
    assert "--index-url" not in " ".join(locked), "PyPI stays the main index"
    # Then the project alone, adding nothing the lock did not pin.
    project = [a for a in installs if "." in a]
    assert project == [["--no-cache-dir", "--no-deps", "--no-build-isolation", "."]], installs
    assert installs.index(locked) < installs.index(project[0])


def test_the_image_never_installs_an_unpinned_torch() -> None:
    for arguments in pip_installs(_instructions()):
        named = [a for a in arguments if re.match(r"(?i)torch\b", a)]
        assert named == [], f"torch is installed from the lock alone, not {named}"
    lock = (ROOT / "requirements.lock").read_text()
    pin = re.search(r"^torch==(\S+) \\\n\s+--hash=sha256:[0-9a-f]{64}", lock, re.MULTILINE)
    assert pin is not None, "the lock pins torch with its hash"
    assert pin.group(1).endswith("+cpu"), f"the lock's torch is the CPU build, not {pin[1]}"


def test_the_image_runs_python_m_app() -> None:
    commands = [a for k, a in _instructions() if k == "CMD"]
    assert commands and json.loads(commands[-1]) == COMMAND
    assert _service()["command"] == COMMAND
