#!/usr/bin/env python3
"""Writes the LIGGGHTS starting bed and the four wall meshes of the 0.52 fixed gap cell.

The twin grows radii into a random bed; LIGGGHTS reads its bed from a data file. Random
sequential insertion cannot reach a solid fraction of 0.52 in a 4 mm gap, so the beads start
on a staggered lattice that fits between the walls without overlaps, thinned at random (seeded)
to the twin's count, with small random velocities (the twin's 0.05 m/s per component). The
warm-up shears the lattice away.

With --gap-m the lattice fills a taller gap and the lid starts there (a servo lid then
brings it down onto the bed: `load_control.in`); --wall-height-m makes the side walls and
the box taller than the gap, so the lid can rise.

Usage: make_bed.py OUT_DIR [--seed N] [--count N] [--gap-m H] [--wall-height-m W]
"""

import argparse
import math
import os
import random

# The twin's fixed_gap scene (scenes/fixed_gap.toml over the defaults in twin/src/scene/mod.rs).
DIAMETER_M = 0.787e-3
DENSITY_KG_M3 = 2550.0
GAP_M = 4.0e-3
WIDTH_M = 19.0e-3
LENGTH_M = 30.0e-3
SOLID_FRACTION = 0.52
SPEED_SD_M_S = 0.05
# Room outside the walls in y and z, so that a bead pushed through a wall is not lost at once.
BOX_MARGIN_M = 1.0e-3


def twin_bead_count():
    bead_volume = math.pi / 6.0 * DIAMETER_M**3
    return round(SOLID_FRACTION * LENGTH_M * WIDTH_M * GAP_M / bead_volume)


def lattice_sites(gap_m):
    """Body-centred layers: each layer a rectangular grid, every other one shifted by half a
    cell in x and z, spaced in y so that neighbours in adjacent layers are at least D apart."""
    radius = DIAMETER_M / 2.0
    clearance = 1.0e-3 * DIAMETER_M
    nx = int(LENGTH_M / (DIAMETER_M * 1.02))  # periodic in x: spacing L / nx
    ax = LENGTH_M / nx
    z_lo, z_hi = radius + clearance, WIDTH_M - radius - clearance
    nz = int((z_hi - z_lo) / (DIAMETER_M * 1.02)) + 1
    az = (z_hi - z_lo) / (nz - 1)
    y_lo, y_hi = radius + clearance, gap_m - radius - clearance
    min_dy = math.sqrt(max(DIAMETER_M**2 * 1.0004 - (ax / 2) ** 2 - (az / 2) ** 2, 0.0))
    ny = int((y_hi - y_lo) / min_dy) + 1
    dy = (y_hi - y_lo) / (ny - 1)
    assert dy >= min_dy and ax >= DIAMETER_M and az >= DIAMETER_M
    sites = []
    for j in range(ny):
        shift = (j % 2) * 0.5
        for i in range(nx):
            for k in range(nz - (j % 2)):
                sites.append(((i + shift) * ax, y_lo + j * dy, z_lo + (k + shift) * az))
    return sites


def write_data(path, count, seed, gap_m, wall_height_m):
    rng = random.Random(seed)
    sites = lattice_sites(gap_m)
    if len(sites) < count:
        raise SystemExit(f"lattice holds {len(sites)} beads, {count} asked")
    chosen = rng.sample(sites, count)
    with open(path, "w") as out:
        out.write("sheartwin 0.52 fixed gap: starting bed (benches/liggghts/make_bed.py)\n\n")
        out.write(f"{count} atoms\n1 atom types\n\n")
        out.write(f"0.0 {LENGTH_M:.9g} xlo xhi\n")
        out.write(f"{-BOX_MARGIN_M:.9g} {wall_height_m + BOX_MARGIN_M:.9g} ylo yhi\n")
        out.write(f"{-BOX_MARGIN_M:.9g} {WIDTH_M + BOX_MARGIN_M:.9g} zlo zhi\n\n")
        out.write("Atoms\n\n")
        for n, (x, y, z) in enumerate(chosen, start=1):
            out.write(f"{n} 1 {DIAMETER_M:.9g} {DENSITY_KG_M3:.9g} {x:.9g} {y:.9g} {z:.9g}\n")
        out.write("\nVelocities\n\n")
        for n in range(1, count + 1):
            v = [rng.gauss(0.0, SPEED_SD_M_S) for _ in range(3)]
            out.write(f"{n} {v[0]:.6g} {v[1]:.6g} {v[2]:.6g} 0 0 0\n")
    return len(sites)


def write_rectangle_stl(path, corners):
    """Two triangles over the rectangle a-b-c-d (ASCII STL)."""
    a, b, c, d = corners
    name = os.path.splitext(os.path.basename(path))[0]
    with open(path, "w") as out:
        out.write(f"solid {name}\n")
        for tri in ((a, b, c), (a, c, d)):
            out.write("  facet normal 0 0 0\n    outer loop\n")
            for p in tri:
                out.write(f"      vertex {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}\n")
            out.write("    endloop\n  endfacet\n")
        out.write(f"endsolid {name}\n")


def write_meshes(out_dir, gap_m, wall_height_m):
    L, H, S, W = LENGTH_M, gap_m, wall_height_m, WIDTH_M
    write_rectangle_stl(f"{out_dir}/floor.stl", [(0, 0, 0), (L, 0, 0), (L, 0, W), (0, 0, W)])
    write_rectangle_stl(f"{out_dir}/lid.stl", [(0, H, 0), (L, H, 0), (L, H, W), (0, H, W)])
    write_rectangle_stl(f"{out_dir}/inner.stl", [(0, 0, 0), (L, 0, 0), (L, S, 0), (0, S, 0)])
    write_rectangle_stl(f"{out_dir}/outer.stl", [(0, 0, W), (L, 0, W), (L, S, W), (0, S, W)])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--count", type=int, default=twin_bead_count())
    parser.add_argument("--gap-m", type=float, default=GAP_M)
    parser.add_argument("--wall-height-m", type=float, default=None)
    args = parser.parse_args()
    wall_height_m = args.wall_height_m or args.gap_m
    os.makedirs(args.out_dir, exist_ok=True)
    sites = write_data(f"{args.out_dir}/bed.data", args.count, args.seed, args.gap_m, wall_height_m)
    write_meshes(args.out_dir, args.gap_m, wall_height_m)
    print(f"beads {args.count} on {sites} lattice sites; meshes floor lid inner outer")


if __name__ == "__main__":
    main()
