"""``vmatch worker``: refuses to start without the queue backend, or with a bad queue name or
setting, in one line (exit 2); no broker is needed to check that."""

from __future__ import annotations

import pytest

from app.cli import build_parser, main


def test_defaults():
    args = build_parser().parse_args(["worker"])
    assert (args.name, args.also_queues, args.data_dir) == (None, "", None)


def test_without_the_celery_backend_it_says_what_to_set(monkeypatch, capsys):
    monkeypatch.delenv("VMATCH_JOB_BACKEND", raising=False)
    assert main(["worker"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "set VMATCH_JOB_BACKEND=celery" in err


@pytest.mark.parametrize(
    "env, argv, needle",
    [
        ({"VMATCH_JOB_BACKEND": "celery"}, ["worker", "--also-queues", "a,b c"], "bad queue name 'b c'"),
        ({"VMATCH_JOB_BACKEND": "rabbit"}, ["worker"], "bad setting: job_backend"),
        ({"VMATCH_JOB_BACKEND": "celery", "VMATCH_JOB_LEASE_S": "0"}, ["worker"], "bad setting: job_lease_s"),
    ],
)
def test_bad_settings_are_one_line_exit_2(monkeypatch, capsys, env, argv, needle):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and needle in err, err
