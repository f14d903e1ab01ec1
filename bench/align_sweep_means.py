"""Means of align_sweep tables: python3 bench/align_sweep_means.py TABLE...

Each TABLE is the output of `cargo run --release -p dpvo-trainer --example
align_sweep -- FLASH DATA SEQ LENGTHS [acceptance]` for one sequence (its name
is the column's heading). Prints one row per setting: t_err % on each table,
their mean, the mean r_err °/100 m and the mean share of motions refined.
Settings missing from a table are left out.
"""
import os
import sys
from statistics import mean


def rows(path):
    """{setting: (t_err, r_err, share or None)} of one align_sweep table."""
    found = {}
    with open(path) as f:
        for line in f:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) != 5 or cells[0] in ("setting", "") or cells[0].startswith("-"):
                continue
            share = None if cells[4] == "—" else float(cells[4])
            found[cells[0]] = (float(cells[1]), float(cells[2]), share)
    return found


def main(paths):
    if not paths:
        sys.exit(__doc__)
    tables = [rows(p) for p in paths]
    settings = [s for s in tables[0] if all(s in t for t in tables)]
    names = [os.path.basename(p).rsplit(".", 1)[0] for p in paths]
    print("| setting | " + " | ".join(names) + " | mean t_err % | mean r_err °/100 m | refined |")
    print("|---|" + "---:|" * (len(names) + 3))
    for s in settings:
        t = [tab[s][0] for tab in tables]
        r = mean(tab[s][1] for tab in tables)
        shares = [tab[s][2] for tab in tables if tab[s][2] is not None]
        share = f"{mean(shares):.2f}" if shares else "—"
        print(f"| {s} | " + " | ".join(f"{x:.2f}" for x in t) + f" | {mean(t):.2f} | {r:.1f} | {share} |")


if __name__ == "__main__":
    main(sys.argv[1:])
