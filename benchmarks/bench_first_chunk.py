"""Benchmark: size and worker time of a sweep's first chunks (how much a kill early in a sweep loses).

For a few sweeps (the liu2018 speed study, on which most closed loops diverge early, and
geared_two_link with 2 and 4 plant modes per link, on which every case runs its full 5 s),
prints the first chunk's size as chosen now (from the measured cost of the spec's own first
case, ``flexarm.experiments.sweep.runner.measure_case_seconds``) and as the fixed per-step estimate alone
would choose it, and the worker time the first chunks actually took (sum of their cases'
``elapsed_s``), from a run with 2 local processes.  Target: about 1 s (``CHUNK_SECONDS``).

    python benchmarks/bench_first_chunk.py [--chunks 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from flexarm.experiments.sweep import build_spec, run_sweep
from flexarm.experiments.sweep.runner import CHUNK_SECONDS, auto_chunk_size, measure_case_seconds

SPECS = {
    "liu2018, adrc-npd, 120 speeds, +24.75 kg, 5 s": dict(controller="adrc-npd", speed="1:50:120", payload="24.75",
                                                          duration=5.0),
    "geared_two_link, 3 controllers x 40 speeds, 5 s": dict(case="geared_two_link", controller="pd,adrc-pd,adrc-npd",
                                                            speed="1:10:40", duration=5.0),
    "geared_two_link, 4 plant modes, 3 x 40, 5 s": dict(case="geared_two_link", controller="pd,adrc-pd,adrc-npd",
                                                        speed="1:10:40", plant_modes="4", duration=5.0),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--chunks", type=int, default=3, help="first chunks to report")
    args = ap.parse_args()
    print(f"target worker time of a chunk: {CHUNK_SECONDS['processes']} s")
    for label, kw in SPECS.items():
        spec = build_spec(**kw)
        t0 = time.perf_counter()
        est = measure_case_seconds(spec)
        probe_s = time.perf_counter() - t0
        new = auto_chunk_size(spec, spec.n_cases, 2, "processes", case_seconds=est)
        old = auto_chunk_size(spec, spec.n_cases, 2, "processes")
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "store"
            run_sweep(spec, out, workers=2, progress=False, compact=False)
            parts = sorted((out / "metrics.parquet").glob("part-*.parquet"))
            tables = [pq.read_table(p).to_pandas() for p in parts]
        # parts are named by writer tag and sequence number: the first written come first
        firsts = tables[: args.chunks]
        sizes = [len(t) for t in firsts]
        work = [t["elapsed_s"].sum() for t in firsts]
        per_case = pd.concat(tables)["elapsed_s"].mean()
        print(f"\n{label}: {spec.n_cases} cases")
        print(f"  measured case cost {est:.4f} s (probe {probe_s:.2f} s); mean case in the run {per_case:.4f} s")
        print(f"  first chunk size: {new} (fixed per-step estimate alone: {old})")
        print(f"  first {len(firsts)} chunks: sizes {sizes}, worker time " + ", ".join(f"{w:.2f} s" for w in work))


if __name__ == "__main__":
    main()
