"""compose.yaml and the Dockerfile agree with the code they deploy (no Docker daemon here:
this checks what a `docker compose up` would rely on, without running it)."""

from pathlib import Path

import pytest
import yaml

from app.cli import main as cli_main
from app.core.config import Settings

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())


def _env(service: dict) -> dict:
    env = service.get("environment", {})
    return env if isinstance(env, dict) else dict(e.split("=", 1) for e in env)


class TestSmoke:
    def test_the_four_services(self, compose):
        assert {"api", "worker", "redis", "postgres"} <= set(compose["services"])

    def test_api_and_worker_build_the_project_image(self, compose):
        for name in ("api", "worker"):
            svc = compose["services"][name]
            assert svc.get("build") in (".", {"context": "."}), name
            assert (ROOT / "Dockerfile").is_file()


class TestFeature:
    def test_every_vmatch_variable_is_a_setting(self, compose):
        """A misspelt VMATCH_ variable is silently ignored by pydantic-settings: catch it here."""
        fields = {f"VMATCH_{name.upper()}" for name in Settings.model_fields}
        for name in ("api", "worker"):
            env = _env(compose["services"][name])
            unknown = {k for k in env if k.startswith("VMATCH_")} - fields
            assert not unknown, f"{name}: {sorted(unknown)} are not settings"
            assert env["VMATCH_JOB_BACKEND"] == "celery"
            assert env["VMATCH_BROKER_URL"].startswith("redis://redis:")
            assert "@postgres:" in env["VMATCH_DATABASE_URL"]

    def test_api_and_worker_share_the_store(self, compose):
        vols = [set(compose["services"][n].get("volumes", [])) for n in ("api", "worker")]
        store = _env(compose["services"]["api"])["VMATCH_STORE_DIR"]
        assert any(v.endswith(":" + store) for v in vols[0] & vols[1])

    @pytest.mark.parametrize("service", ["api", "worker"])
    def test_the_command_is_a_cli_command(self, compose, service, capsys):
        cmd = compose["services"][service]["command"]
        assert cmd[0] == "vmatch"
        with pytest.raises(SystemExit) as e:
            cli_main([cmd[1], "--help"])
        assert e.value.code == 0

    def test_the_image_installs_the_queue_and_postgres_extras(self):
        text = (ROOT / "Dockerfile").read_text()
        assert "queue" in text and "postgres" in text
