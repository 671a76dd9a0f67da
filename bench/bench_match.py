"""A match end to end through the service, with boxes: ``POST /v1/match`` of apollo-dev pairs.

    .venv/bin/python -m bench.bench_match [--pairs 5] [--repeat 1]

Each pair is two images of one apollo-dev gallery vehicle with their boxes.json boxes, sent as
a user would (multipart upload, spectrum visible, method full, template views on: the default
service), timed from the request to the answer; the same pairs once with the evidence
(``VMATCH_EVIDENCE`` on, the default) and once without (NMD calibration only), side by side in
one run. Printed: median and p90 per setting, the evidence's share, and what the answer said.
Target (#26): median ≤ 3 s with boxes (quiet).
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from bench.common import parser, run, shared_data, table


def _pairs(n: int) -> list[tuple[Path, Path, str, str]]:
    gal = shared_data() / "apollo-dev" / "galleries"
    boxes = json.loads((gal / "boxes.json").read_text())
    out = []
    for v in sorted(p for p in gal.iterdir() if p.is_dir()):
        a, b = sorted(v.glob("*.png"))[:2]
        box = lambda p: ",".join(str(round(x)) for x in boxes[f"{v.name}/{p.name}"])  # noqa: E731
        out.append((a, b, box(a), box(b)))
        if len(out) == n:
            break
    return out


def _time(client, pairs, repeat: int) -> tuple[list[float], list[dict]]:
    times, answers = [], []
    for _ in range(repeat):
        for a, b, ba, bb in pairs:
            t = time.perf_counter()
            r = client.post(
                "/v1/match",
                files=[
                    ("reference", (a.name, a.read_bytes(), "image/png")),
                    ("target", (b.name, b.read_bytes(), "image/png")),
                ],
                data={"reference_bbox": ba, "target_bbox": bb},
            )
            times.append(time.perf_counter() - t)
            assert r.status_code == 200, r.text
            answers.append(r.json())
    return times, answers


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    pairs = _pairs(args.pairs)
    rows, said = [], []
    for evidence in (True, False):
        with tempfile.TemporaryDirectory(prefix="vmatch-bench-match-") as tmp:
            settings = Settings(data_dir=Path(tmp), database_url=None, api_key=None, evidence=evidence)
            with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
                _time(client, pairs[:1], 1)  # warm-up: templates, renderer, view library
                times, answers = _time(client, pairs, args.repeat)
        med, p90 = statistics.median(times), sorted(times)[int(0.9 * (len(times) - 1))]
        rows.append([("all the evidence" if evidence else "NMD calibration only"), f"{med:.2f}", f"{p90:.2f}"])
        said.append([f"{a['decision']} {a['p_same']:.2f}" for a in answers])
    table(
        f"POST /v1/match with boxes, {len(pairs)} apollo-dev same-vehicle pairs x {args.repeat}",
        ["decided by", "median s", "p90 s"],
        rows,
    )
    print("answers (evidence):", ", ".join(said[0]))
    print("answers (NMD only):", ", ".join(said[1]))


if __name__ == "__main__":
    run(main)
