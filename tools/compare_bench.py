#!/usr/bin/env python3
"""Joins two bench JSONs (`vidm bench --json`, tools/torch_baseline.py --json) by row name:

    python tools/compare_bench.py A.json B.json [--markdown]

prints each side's header, then per row both times, their ratio (B time / A time: > 1 means A is
faster), both GFLOP/s or GB/s, what bounds A (FLOPs or bytes), each side's fraction of its own
floor, and A's fraction of the roofline at its adapter's peaks (vidm's JSON only; the PyTorch
baseline has no register-only FMA). Standard library only.
"""

import argparse
import json
import math


def fmt(v, pct=False):
    if v is None or not math.isfinite(v):
        return "-"
    if pct:
        return f"{v * 100:.1f}%" if v < 0.1 else f"{v * 100:.0f}%"
    a = abs(v)
    return f"{v:.0f}" if a >= 100 else f"{v:.1f}" if a >= 10 else f"{v:.2f}" if a >= 1 else f"{v:.3f}"


def header(tag, r):
    peaks = (f"; adapter peaks: arithmetic {fmt(r['arith_peak_gflops'])} GFLOP/s, streaming {fmt(r['stream_peak_gbps'])} GB/s"
             if "arith_peak_gflops" in r else "")
    return (f"{tag}: {r['tool']} on {r['adapter']} ({r['backend']}, {r['driver']}); {r['timing']}; {r['date']}, "
            f"{'short' if r.get('short') else 'full'}, load {r.get('load_before')} -> {r.get('load_after')}; "
            f"best GEMM {fmt(r['best_gemm_gflops'])} GFLOP/s, best streaming {fmt(r['best_stream_gbps'])} GB/s{peaks}")


def rate(r):
    """GFLOP/s, or GB/s for rows without FLOPs."""
    return f"{fmt(r['gflops'])} GF/s" if r["gflop"] > 0 else f"{fmt(r['gbps'])} GB/s"


def table(head, rows, markdown):
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    width = [max(len(x) for x in col) for col in zip(head, *rows)]
    line = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, width))).rstrip()
    return "\n".join([line(head), line(["-" * w for w in width])] + [line(r) for r in rows])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args()
    a, b = (json.load(open(p)) for p in (args.a, args.b))
    print(header("A", a))
    print(header("B", b))
    print()
    by_name = {r["name"]: r for r in b["rows"]}
    names = [r["name"] for r in a["rows"]] + [n for n in by_name if n not in {r["name"] for r in a["rows"]}]
    rows_a = {r["name"]: r for r in a["rows"]}
    out = []
    for n in names:
        ra, rb = rows_a.get(n), by_name.get(n)
        get = lambda r, k: r.get(k) if r else None
        ratio = rb["time_ms"] / ra["time_ms"] if ra and rb else None
        out.append([n, fmt(get(ra, "time_ms")), fmt(get(rb, "time_ms")), fmt(ratio),
                    rate(ra) if ra else "-", rate(rb) if rb else "-", get(ra, "bound") or "-",
                    fmt(get(ra, "of_floor"), True), fmt(get(rb, "of_floor"), True), fmt(get(ra, "of_roofline"), True)])
    head = ["row", "A ms", "B ms", "B/A time", "A rate", "B rate", "A bound", "A of floor", "B of floor", "A of roofline"]
    print(table(head, out, args.markdown))


if __name__ == "__main__":
    main()
