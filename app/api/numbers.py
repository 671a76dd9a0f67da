"""Bounded numbers for request fields: every number that enters the service is finite and in
range at the schema edge, so a 422 names the field and its limits before anything runs.

Limits are generous for real use and far from float trouble. Worked numbers: a time of
1e17 s is refused (``Seconds`` stops at +-1e12 s, 31,700 years, where a 0.05 s step still
advances); a camera distance of 1e308 m is refused (``Metres`` stops at 1,000 km; 1,000 km at
0.1 km/h is 3.6e7 s of travel, still finite); a cursor of 2^63 is refused (``Cursor`` stops at
2^63 - 1, SQLite's largest INTEGER).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Query
from pydantic import Field

from engine.handover.fused import MAX_DISTANCE_M, MAX_SPEED_KMH, MIN_SPEED_KMH
from engine.handover.times import MAX_ABS_TIME_S

MAX_CURSOR = 2**63 - 1
MAX_POSITION_M = 1e7  # a camera's place along a road: within 10,000 km of the origin

Seconds = Annotated[
    float,
    Field(
        ge=-MAX_ABS_TIME_S,
        le=MAX_ABS_TIME_S,
        allow_inf_nan=False,
        description=f"seconds of the cameras' common clock, within +-{MAX_ABS_TIME_S:g}",
    ),
]
Speed = Annotated[
    float,
    Field(
        ge=MIN_SPEED_KMH,
        le=MAX_SPEED_KMH,
        allow_inf_nan=False,
        description=f"km/h, {MIN_SPEED_KMH:g} to {MAX_SPEED_KMH:g}",
    ),
]
Metres = Annotated[
    float,
    Field(gt=0, le=MAX_DISTANCE_M, allow_inf_nan=False, description=f"metres, above 0 and at most {MAX_DISTANCE_M:g}"),
]
Position = Annotated[
    float,
    Field(
        ge=-MAX_POSITION_M,
        le=MAX_POSITION_M,
        allow_inf_nan=False,
        description=f"metres along the road, within +-{MAX_POSITION_M:g}",
    ),
]
Pixels = Annotated[int, Field(ge=1, le=100_000, description="pixels, 1 to 100,000")]


def cursor_query(description: str = "return records after this sequence number"):
    """A ``since=`` query parameter: 0 to 2^63 - 1."""
    return Query(ge=0, le=MAX_CURSOR, description=description)


Cursor = Annotated[int, cursor_query()]
