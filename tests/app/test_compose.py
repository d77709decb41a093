"""docker-compose.yml is checked by parsing it (no Docker engine runs here)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[2]


def test_compose_file_declares_the_console_service() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    service = compose["services"]["console"]
    assert "python" in service["command"] and "app" in service["command"]
    assert "--workers" not in " ".join(service["command"])  # one worker (docs/architecture.md §4)
    assert any(str(p).endswith(":8000") for p in service["ports"])
    volume, target = service["volumes"][0].split(":")
    assert volume in compose["volumes"] and target.endswith("/var")
    assert "PLBA_ADMIN_TOKEN" in service["environment"]
    assert "${PLBA_ADMIN_TOKEN" in service["environment"]["PLBA_ADMIN_TOKEN"]
    assert "/api/health" in " ".join(service["healthcheck"]["test"])
    assert (ROOT / service["build"]["dockerfile"]).exists()
