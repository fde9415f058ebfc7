"""Side-by-side summary of two ``nlgshimmy reproduce`` folders (e.g. the paper's start and
``--start static``): region counts, Fig. 14's point B, the Case 3 vs Case 2 no-shimmy line.

``python bench/compare_starts.py PAPER_DIR STATIC_DIR [--labels paper,static]``. Reads
``DIR/maps/<case>/map.nc`` only (no runs). Prints markdown tables:

* counts of the stable (no-shimmy: stable + decaying) and rotational-dominant points of Cases
  3, 4, 4a-4c, over the whole grid and at Fz >= 100 kN, and the largest |eta_rate| (stroke
  still moving in the window, m/s) over each 9th-order map;
* point B (the rotational-dominant point common to the Case 3 and Case 4 maps that Fig. 14
  uses, :func:`~nlgshimmy.analysis.nonlinear.maps.common_points`) of each folder, with the
  Case 3 and Case 4 classes and psi amplitudes there in both folders;
* the no-shimmy line: for each V the lowest grid Fz with shimmy in Case 2 and Case 3.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

CASES9 = ("case3", "case4", "case4a", "case4b", "case4c")


def _load(folder: Path, case: str):
    from nlgshimmy.analysis.nonlinear.maps import ShimmyMap

    return ShimmyMap.load(folder / "maps" / case / "map.nc")


def _onset(m) -> list[float | None]:
    """Lowest grid Fz [N] with shimmy (not stable/decaying) for each V (None: none)."""
    from nlgshimmy.analysis.nonlinear.metrics import NO_SHIMMY

    lab = m.labels()
    F = m.dataset["Fz"].values
    out = []
    for i in range(lab.shape[0]):
        shim = [j for j in range(lab.shape[1]) if str(lab[i, j]) not in NO_SHIMMY]
        out.append(float(F[shim[0]]) if shim else None)
    return out


def main(argv=None) -> int:
    from nlgshimmy.analysis.nonlinear.maps import common_points
    from nlgshimmy.analysis.nonlinear.metrics import NO_SHIMMY

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs=2, type=Path)
    ap.add_argument("--labels", default="paper start,static start")
    a = ap.parse_args(argv)
    labels = a.labels.split(",")
    maps = {lab: {c: _load(d, c) for c in ("case2", *CASES9)} for lab, d in zip(labels, a.dirs, strict=True)}

    print("| case | " + " | ".join(f"{lab}: stable / rotational (all) | {lab}: stable / rotational "
                                   "(Fz >= 100 kN) | max abs eta_rate [m/s]" for lab in labels) + " |")
    print("|---|" + "---|---|---|" * len(labels))
    for c in CASES9:
        cells = []
        for lab in labels:
            m = maps[lab][c]
            lab_arr = m.labels().astype(str)
            high = m.dataset["Fz"].values >= 1e5
            n_all = lab_arr.size
            n_hi = lab_arr[:, high].size
            st = np.isin(lab_arr, NO_SHIMMY)
            rot = lab_arr == "rotational-dominant"
            rates = m.dataset["eta_rate"].values if "eta_rate" in m.dataset else np.full(1, np.nan)
            rate = float(np.nanmax(np.abs(rates)))
            cells += [f"{st.sum()} / {rot.sum()} of {n_all}",
                      f"{st[:, high].sum()} / {rot[:, high].sum()} of {n_hi}", f"{rate:.2g}"]
        print(f"| {c} | " + " | ".join(cells) + " |")

    print()
    print("| point B of | V [m/s], Fz [kN] | " + " | ".join(f"{lab}: Case 3 | {lab}: Case 4 | {lab}: 4 vs 3"
                                                     for lab in labels) + " |")
    print("|---|---|" + "---|---|---|" * len(labels))
    for owner in labels:
        pts = common_points([maps[owner]["case3"], maps[owner]["case4"]])
        B = pts.get("B")
        if B is None:
            print(f"| {owner} | (none) |" + " - | - | - |" * len(labels))
            continue
        cells = []
        for lab in labels:
            amps = []
            for c in ("case3", "case4"):
                ds = maps[lab][c].dataset
                i = int(np.argmin(np.abs(ds["V"].values - B[0])))
                j = int(np.argmin(np.abs(ds["Fz"].values - B[1])))
                cls = str(maps[lab][c].labels()[i, j])
                amps.append((cls, float(ds["psi_amp"].values[i, j])))
            change = 100 * (amps[1][1] / amps[0][1] - 1)
            cells += [f"{amps[0][0]}, psi {amps[0][1]:.3g} rad",
                      f"{amps[1][0]}, psi {amps[1][1]:.3g} rad", f"{change:+.0f} %"]
        print(f"| {owner} | {B[0]:.1f}, {B[1] / 1e3:.0f} | " + " | ".join(cells) + " |")

    print()
    V = maps[labels[0]]["case2"].dataset["V"].values
    lines = {lab: (_onset(maps[lab]["case2"]), _onset(maps[lab]["case3"])) for lab in labels}
    heads = " | ".join(f"Case 3 onset, {lab} [kN]" for lab in labels)
    print(f"| V [m/s] | Case 2 onset [kN] | {heads} |")
    print("|---|---|" + "---|" * len(labels))

    def kn(v):
        return "none" if v is None else f"{v / 1e3:.0f}"

    for i, v in enumerate(V):
        row = " | ".join(kn(lines[lab][1][i]) for lab in labels)
        print(f"| {v:.1f} | {kn(lines[labels[0]][0][i])} | {row} |")
    for lab in labels:
        c2, c3 = lines[lab]
        same = sum(1 for x, y in zip(c2, c3, strict=True) if x == y)
        print(f"{lab}: Case 3 onset equals Case 2's at {same} of {len(V)} speeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
