"""Regenerate tests/golden/: the three golden summaries, and each figure's tolerance measured across CPU kernels.

The closed loop is deterministic on one machine but not across CPUs: OpenBLAS, numpy and OpenCV each pick their
kernels (AVX2, AVX-512, ...) at run time, the kernels round differently, and the loop's feedback carries a last-bit
difference into the fourth digit of a figure. This script runs the golden runs once per kernel choice, each in a
process of its own (OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES, OPENCV_CPU_DISABLE), records the summary this
process's machine gives as it is, and gives every figure a tolerance of SPREAD_FACTOR times its spread over the
variants (at least FLOOR_RELATIVE of it, where the variants agree). What no variant moved (statuses, decisions,
echoed configuration, strings) stays exact.

    python scripts/golden_spread.py          # about 12 s a variant, 13 variants
"""

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
sys.path.insert(0, str(ROOT / "tests"))

from test_golden import RUNS, TOLERANCES, flatten, golden_summary  # noqa: E402

# Kernel choices a machine of this kind may make: OpenBLAS's core types (what it detects on Intel and AMD parts of the
# last decade), numpy's SIMD levels (AVX-512, AVX2 only, SSE4 only), OpenCV's dispatch with and without AVX-512.
BLAS = ("", "Haswell", "SkylakeX", "Zen", "Sandybridge")
NUMPY = ("", "X86_V4 AVX512_ICL", "X86_V3 X86_V4 AVX512_ICL")
OPENCV = ("", "AVX512-SKX,AVX512-CLX")
SPREAD_FACTOR = 4.0  # another CPU is one more draw of the same spread: four times the range seen over 13 draws
FLOOR_RELATIVE = 1e-3  # a figure no variant moved may still move by this share on a CPU none of them is


def variants() -> list[dict[str, str]]:
    """The environments to run under: every BLAS core type with numpy as detected, every numpy level and OpenCV
    choice with the BLAS as detected, and the oldest of all three together."""
    chosen = [{"OPENBLAS_CORETYPE": b} for b in BLAS]
    chosen += [{"NPY_DISABLE_CPU_FEATURES": n} for n in NUMPY[1:]]
    chosen += [{"OPENCV_CPU_DISABLE": c} for c in OPENCV[1:]]
    chosen += [
        dict(zip(("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES"), pair))
        for pair in itertools.product(("SkylakeX", "Sandybridge"), NUMPY[1:])
    ]
    chosen.append(
        {
            "OPENBLAS_CORETYPE": "Sandybridge",
            "NPY_DISABLE_CPU_FEATURES": NUMPY[2],
            "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX2,FMA3,AVX,FP16,AVX_VNNI",
        }
    )
    return chosen


def _floor(path: str, value: int | float) -> float:
    """The tolerance of a figure no variant moved: a share of a float; none for a count or a decision, but for the
    frame counts, which follow the run's end by one frame when sim_time_s moves by its floor (a control period)."""
    if isinstance(value, float):
        return FLOOR_RELATIVE * abs(value)
    return 1 if path.startswith("pose_estimate.") else 0


def run_under(extra: dict[str, str]) -> dict:
    """Every golden summary, run in a fresh process under these variables ("" unsets one)."""
    env = {k: v for k, v in os.environ.items() if k not in extra}
    env.update({k: v for k, v in extra.items() if v})
    code = (
        "import json, sys; from test_golden import RUNS, golden_summary; "
        "json.dump({f'{n}_{s}': golden_summary(n, s) for n, s in RUNS}, sys.stdout)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT / "tests", capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"the golden runs failed under {extra}: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout)


def main() -> None:
    here = {f"{n}_{s}": golden_summary(n, s) for n, s in RUNS}
    draws = []
    for extra in variants():
        draws.append(run_under(extra))
        print(f"ran {extra or 'as detected'}", file=sys.stderr)
    tolerances = {}
    for key, summary in here.items():
        field_tolerances = {}
        for path, value in flatten(summary).items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                continue
            seen = [value, *(flatten(d[key]).get(path, value) for d in draws)]
            spread = max(seen) - min(seen)
            field_tolerances[path] = SPREAD_FACTOR * spread if spread else _floor(path, value)
        tolerances[key] = {p: t for p, t in sorted(field_tolerances.items()) if t}
        (GOLDEN / f"{key}.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    note = {
        "how": "scripts/golden_spread.py: SPREAD_FACTOR x the spread over the kernel variants, or FLOOR_RELATIVE",
        "variants": variants(),
        "runs": tolerances,
    }
    TOLERANCES.write_text(json.dumps(note, indent=1, sort_keys=True))
    print(f"wrote {len(here)} golden summaries and {TOLERANCES.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
