"""dustcal's outputs read by the users' own tools (`.ci/run` runs it; docs/outputs.md).

ASE (and OVITO's Python module where it installs) read the trajectories of a pull and a
shear run, meshio reads an SPH snapshot series through its .pvd, pandas and polars read
every CSV under the given folders with no options. Each check compares what the reader
sees with the run's own summary.json; any mismatch raises and the script exits non-zero.

Usage: python read_outputs.py --grain DIR [DIR ...] --sph DIR --csv-root DIR [DIR ...]
"""

import argparse
import json
import pathlib
import sys
import xml.etree.ElementTree as ET


def summary(d):
    return json.loads((d / "summary.json").read_text())


def check_trajectory(d, with_ovito):
    import ase.io

    s = summary(d)
    frames = ase.io.read(d / "trajectory.xyz", index=":")
    assert len(frames) == s["trajectory_frames"], (len(frames), s["trajectory_frames"])
    for k, f in enumerate(frames):
        assert len(f) == s["particles"], (k, len(f))
        assert f.info["frame"] == k
        for name in ("velo", "omega", "force", "radius", "n_c", "broken"):
            assert name in f.arrays, (name, list(f.arrays))
    last = frames[-1]
    assert last.info["step"] == s["steps"], (last.info["step"], s["steps"])
    assert abs(last.info["time_s"] - s["steps"] * s["dt_s"]) <= 1e-9 * last.info["time_s"]
    assert last.info["contacts"] == s["contacts"]
    assert int(last.arrays["n_c"].sum()) == 2 * s["contacts"]
    steps = [f.info["step"] for f in frames]
    assert steps == sorted(set(steps)), steps
    bonds = ase.io.read(d / "bonds.xyz", index=":")
    assert len(bonds) == s["bond_frames"]
    assert len(bonds[-1]) == s["contacts"]
    assert bonds[-1].info["step"] == s["steps"]
    for name in ("grain_i", "grain_j", "distance_um", "stretch_nm"):
        assert name in bonds[-1].arrays
    print(f"ASE: {d.name}: {len(frames)} frames of {len(last)} grains, {len(bonds)} bond frames")
    if with_ovito:
        from ovito.io import import_file

        p = import_file(str(d / "trajectory.xyz"))
        assert p.source.num_frames == len(frames)
        data = p.compute(p.source.num_frames - 1)
        for prop in ("Position", "Velocity", "Angular Velocity", "Force", "Radius", "broken"):
            assert prop in data.particles, (prop, list(data.particles.keys()))
        assert data.particles.count == s["particles"]
        assert data.attributes["step"] == s["steps"]
        print(f"OVITO: {d.name}: {p.source.num_frames} frames")


def check_sph(d):
    import meshio

    s = summary(d)
    pvds = sorted(d.glob("*.pvd"))
    assert pvds, f"no .pvd in {d}"
    for pvd in pvds:
        sets = ET.parse(pvd).getroot().iter("DataSet")
        entries = [(float(e.get("timestep")), e.get("file")) for e in sets]
        assert len(entries) >= 2, entries
        times = [t for t, _ in entries]
        assert times == sorted(times) and times[0] == 0.0, times
        for t, f in entries:
            m = meshio.read(pvd.parent / f)
            assert m.points.shape[1] == 3
            for name in ("density_kg_m3", "pressure_Pa", "stress_Pa", "velocity_m_s", "h_m"):
                assert name in m.point_data, (name, list(m.point_data))
        last = meshio.read(pvd.parent / entries[-1][1])
        n = last.points.shape[0]
        if "particles" in s:
            assert n == s["particles"], (n, s["particles"])
        print(f"meshio: {pvd.name}: {len(entries)} snapshots, {n} points, t_end = {times[-1]:.3e} s")


def check_csvs(roots):
    import pandas as pd
    import polars as pl

    count = 0
    kinds = set()
    for root in roots:
        for p in sorted(root.rglob("*.csv")):
            df = pd.read_csv(p)
            assert len(df.columns) > 0, p
            assert not any(str(c).startswith("#") for c in df.columns), (p, list(df.columns))
            assert not any(str(c).startswith("Unnamed") for c in df.columns), (p, list(df.columns))
            pl.read_csv(p, infer_schema_length=None)
            side = p.with_name(p.stem + ".meta.json")
            if side.exists():
                meta = json.loads(side.read_text())
                assert [c["name"] for c in meta["columns"]] == list(df.columns), p
                assert meta["rows"] == len(df), (p, meta["rows"], len(df))
            if p.name == "runs.csv" and "dir" in df.columns and len(df):
                row = df.iloc[0]
                run = summary(p.parent / row["dir"])
                key = {"tensile": "tensile_strength_Pa", "shear": "shear_strength_Pa"}.get(
                    json.loads(side.read_text()).get("kind", ""), None
                ) if side.exists() else None
                if key:
                    assert abs(run[key] - row["strength_Pa"]) <= 1e-9 * abs(run[key]), p
                assert int(row["grains"]) == run["particles"], p
            if p.name == "material.csv":
                assert list(df.columns)[0] == "phi" and df["phi"].is_monotonic_increasing, p
            count += 1
            kinds.add(p.name if "figures" not in p.parts else "figures/*.csv")
    assert count > 0, "no CSV found"
    print(f"pandas, polars: {count} CSV files read with no options ({len(kinds)} kinds: {', '.join(sorted(kinds))})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grain", nargs="*", default=[])
    ap.add_argument("--sph", nargs="*", default=[])
    ap.add_argument("--csv-root", nargs="*", default=[])
    ap.add_argument("--ovito", action="store_true", help="also read the trajectories with OVITO")
    a = ap.parse_args()
    for d in a.grain:
        check_trajectory(pathlib.Path(d), a.ovito)
    for d in a.sph:
        check_sph(pathlib.Path(d))
    check_csvs([pathlib.Path(r) for r in a.csv_root + a.grain + a.sph])
    return 0


if __name__ == "__main__":
    sys.exit(main())
