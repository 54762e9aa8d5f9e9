"""Compare the target's CSV with the host's expected values (python3, standard library only).

Usage: python3 check.py run.csv expected.csv
Each column's worst error is taken relative to that column's scale (max |expected|); a column that
is zero up to rounding (max |expected| below 1e-9 in its SI unit, e.g. the yaw of a straight run)
has scale 1, that is, its error is absolute, in its unit.  The tolerance is manifest.json's
"tolerance".  Exit status 1 beyond it, 2 if the files do not match up.
"""
import csv
import json
import sys
from pathlib import Path

ZERO = 1e-9     # below it (SI units) a column is zero up to rounding


def rows(path):
    with open(path) as fh:
        lines = [line for line in fh if not line.startswith("#")]
    reader = csv.reader(lines)
    header = next(reader)
    return header, [[float(v) for v in row] for row in reader if row]


def main(run_path, expected_path):
    tolerance = json.loads((Path(__file__).parent / "manifest.json").read_text())["tolerance"]
    header, run = rows(run_path)
    header_exp, expected = rows(expected_path)
    if header != header_exp or len(run) != len(expected):
        print(f"mismatch: {len(run)} rows {header} against {len(expected)} rows {header_exp}")
        return 2
    worst = 0.0
    for j, name in enumerate(header[1:], start=1):
        # A column that is zero up to rounding (below 1e-9, e.g. the yaw of a straight run) is
        # compared in absolute terms (scale 1 of its unit): its own scale, or any floor near
        # it, would turn rounding noise (1e-17) into a relative error above the tolerance.
        peak = max(abs(r[j]) for r in expected)
        scale = peak if peak >= ZERO else 1.0
        err = max(abs(a[j] - b[j]) for a, b in zip(run, expected)) / scale
        worst = max(worst, err)
        print(f"{name:12s} worst error {err:.3e} of its scale {scale:.4g}")
    ok = worst <= tolerance
    print(f"{'PASS' if ok else 'FAIL'}: worst {worst:.3e}, tolerance {tolerance:.1e} ({len(run)} rows)")
    return 0 if ok else 1


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
