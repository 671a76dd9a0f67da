"""The calibrations in force, one per spectrum, and how a user replaces them.

Order (the first that exists wins): the newest calibration uploaded for the spectrum
(``PUT /v1/calibrations/{spectrum}``, a database row), the file of the setting
(``VMATCH_CALIBRATION_FILE`` for visible, ``VMATCH_NIR_CALIBRATION_FILE`` for nir), the
packaged default (engine.decision.calibration.default_calibration). A calibration that is
missing, malformed or made for the other spectrum is refused with a sentence and the one in
force stays: an upload answers 400; a bad settings file at start is logged and listed under
``problems`` (``GET /v1/calibrations``), and the next in the order is used.

Several API processes share one database: each keeps the calibrations in memory and, at most
every ``VMATCH_CALIBRATION_TTL_S`` (1 s), compares the newest upload's id with the one it
holds, so a PUT or DELETE through one process is in force in all of them a second later (at
once in the process that took it).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

from sqlalchemy import delete, select

from app.db.models import CalibrationRecord
from engine.core.errors import InputError, VmatchError
from engine.decision.calibration import SPECTRA, Calibration, default_calibration, load_calibration, parse_calibration

log = logging.getLogger("vmatch.calibrations")


@dataclass(frozen=True)
class Active:
    calibration: Calibration
    origin: str  # "uploaded", "file <path>" or "default"

    def to_json(self) -> dict:
        return {"origin": self.origin, "calibration": self.calibration.to_json()}


class CalibrationStore:
    """Thread-safe holder of the calibration in force per spectrum (swapped whole, never edited)."""

    def __init__(self, sessions, settings) -> None:
        self._sessions = sessions
        self._settings = settings
        self._lock = threading.Lock()
        self._active: dict[str, Active] = {}
        self._row_id: dict[str, str | None] = {}  # the newest upload's id behind _active (None: none)
        self._checked: dict[str, float] = {}  # monotonic time of the last look at the database
        self._ttl_s = float(getattr(settings, "calibration_ttl_s", 1.0))
        self.problems: list[str] = []

    def _file_setting(self, spectrum: str):
        return self._settings.calibration_file if spectrum == "visible" else self._settings.nir_calibration_file

    def _fallback(self, spectrum: str) -> Active:
        """The settings file's calibration, else the packaged default (a bad file is a problem)."""
        path = self._file_setting(spectrum)
        if path:
            try:
                return Active(load_calibration(path, spectrum), f"file {path}")
            except VmatchError as exc:
                msg = f"{exc}; using the packaged default {spectrum} calibration"
                log.error(msg)
                if msg not in self.problems:
                    self.problems.append(msg)
        return Active(default_calibration(spectrum), "default")

    def _newest(self, s, spectrum: str):
        return s.scalars(
            select(CalibrationRecord)
            .where(CalibrationRecord.spectrum == spectrum)
            .order_by(CalibrationRecord.created_at.desc())
            .limit(1)
        ).first()

    def _install(self, spectrum: str, row) -> None:
        active = None
        if row is not None:
            try:
                active = Active(parse_calibration(row.record, spectrum, "stored calibration"), "uploaded")
            except VmatchError as exc:  # a row written by another version
                if f"{exc}; ignored" not in self.problems:
                    self.problems.append(f"{exc}; ignored")
        active = active or self._fallback(spectrum)
        with self._lock:
            self._active[spectrum] = active
            self._row_id[spectrum] = None if row is None else row.id
            self._checked[spectrum] = time.monotonic()

    def load(self) -> None:
        """At start: each spectrum's newest upload, else its settings file, else the default."""
        with self._sessions() as s:
            rows = {sp: self._newest(s, sp) for sp in SPECTRA}
        for sp in SPECTRA:
            self._install(sp, rows[sp])

    def _check(self, spectrum: str) -> None:
        """Another process may have put or reset a calibration: every ``calibration_ttl_s``
        compare the newest row's id (one indexed query) and reload when it changed."""
        with self._lock:
            fresh = time.monotonic() - self._checked.get(spectrum, -1e9) < self._ttl_s
            known = self._row_id.get(spectrum, "?")
        if fresh:
            return
        with self._sessions() as s:
            newest = s.scalars(
                select(CalibrationRecord.id)
                .where(CalibrationRecord.spectrum == spectrum)
                .order_by(CalibrationRecord.created_at.desc())
                .limit(1)
            ).first()
            if newest == known:
                with self._lock:
                    self._checked[spectrum] = time.monotonic()
                return
            row = self._newest(s, spectrum)
        self._install(spectrum, row)

    def get(self, spectrum: str) -> Calibration:
        return self.active(spectrum).calibration

    def active(self, spectrum: str) -> Active:
        if spectrum not in SPECTRA:
            raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")
        self._check(spectrum)
        with self._lock:
            return self._active[spectrum]

    def put(self, spectrum: str, record: dict) -> Active:
        """Check ``record`` (InputError: malformed or for the other spectrum; nothing changes),
        store it and put it in force."""
        if spectrum not in SPECTRA:
            raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")
        cal = parse_calibration(record, spectrum, "the uploaded calibration")
        with self._sessions() as s:
            row = CalibrationRecord(spectrum=spectrum, record=cal.to_json())
            s.add(row)
            s.commit()
        a = Active(cal, "uploaded")
        with self._lock:
            self._active[spectrum] = a
            self._row_id[spectrum] = row.id
            self._checked[spectrum] = time.monotonic()
        return a

    def reset(self, spectrum: str) -> Active:
        """Forget the uploads of ``spectrum``: the settings file or the default is in force again."""
        if spectrum not in SPECTRA:
            raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")
        with self._sessions() as s:
            s.execute(delete(CalibrationRecord).where(CalibrationRecord.spectrum == spectrum))
            s.commit()
        a = self._fallback(spectrum)
        with self._lock:
            self._active[spectrum] = a
            self._row_id[spectrum] = None
            self._checked[spectrum] = time.monotonic()
        return a
