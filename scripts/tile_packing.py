#!/usr/bin/python3
"""Repeat a settled 3D box packing K x K times in x and z, each copy in a box of its own.

Usage: scripts/tile_packing.py CONFIG PACKING K OUT_DIR

CONFIG is the config that settled PACKING (configs/bed3d_settle.toml): a 3D run whose walls are,
in this order, the floor (y = 0) and the planes x = 0, x = L, z = 0, z = L, with L the box side.
Writes OUT_DIR/packing.h5 (N = K^2 n particles, every pair and wall contact with its history)
and OUT_DIR/config.toml, which runs it: CONFIG's physics and materials, the domain and the outer
planes moved to the K L box, and between neighbouring copies a two-sided plate (a wall seen from
both sides). Every copy then has the walls it settled in, so each one evolves as the original
box does (the same contacts per particle at every K): a packing of the same density at any size,
for scripts/size_scaling.sh (SCENE=bed). The packing format is io/silo_packing.cpp's.
"""
import os
import sys
import tomllib

import h5py
import numpy as np


def copy_attrs(src, dst):
    # With their exact HDF5 types: the engine reads null-terminated fixed-length strings.
    for k in src.attrs:
        a = src.attrs.get_id(k)
        t, sp = a.get_type(), a.get_space()
        buf = np.empty(sp.shape if sp.shape else (), dtype=a.dtype)
        a.read(buf, mtype=t)
        h5py.h5a.create(dst.id, k.encode(), t, sp).write(buf, mtype=t)


def box_side(cfg):
    walls = cfg.get("walls", [])
    pts = [(w.get("type"), w.get("point"), w.get("normal")) for w in walls[:5]]
    want = [[0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]]
    if len(walls) != 5 or any(t != "plane" or list(map(float, n)) != w for (t, p, n), w in zip(pts, want)):
        sys.exit("tile_packing: CONFIG must have exactly five plane walls: floor (normal +y), "
                 "x = 0 (+x), x = L (-x), z = 0 (+z), z = L (-z)")
    L = float(pts[2][1][0])
    if float(pts[4][1][2]) != L or float(pts[1][1][0]) != 0 or float(pts[3][1][2]) != 0:
        sys.exit("tile_packing: CONFIG's box must be [0, L] in x and in z")
    return L


def tile(pk_in, pk_out, L, K):
    tiles = [(a, b) for a in range(K) for b in range(K)]
    with h5py.File(pk_in, "r") as f, h5py.File(pk_out, "w") as g:
        if int(f.attrs["dim"]) != 3:
            sys.exit("tile_packing: PACKING is not 3D")
        copy_attrs(f, g)
        P = f["particles"]
        n = P["x"].shape[0]
        if not (P["id"][:] == np.arange(n)).all():
            sys.exit("tile_packing: PACKING's ids are not 0..n-1")
        gp = g.create_group("particles")
        for name in P:
            v = P[name][:]
            if name == "id":
                out = np.arange(n * K * K)
            elif name == "x":
                out = np.concatenate([v + a * L for a, b in tiles])
            elif name == "z":
                out = np.concatenate([v + b * L for a, b in tiles])
            else:
                out = np.concatenate([v] * len(tiles))
            gp.create_dataset(name, data=out.astype(v.dtype))
            copy_attrs(P[name], gp[name])
        gc = g.create_group("contacts")
        for kind in ("pairs", "walls"):
            C = f["contacts"][kind]
            gk = gc.create_group(kind)
            copy_attrs(C, gk)
            src = {name: C[name][:] for name in C}  # read once, copied per tile
            w0 = src["b"]
            cols = {name: [] for name in C}
            for t, (a, b) in enumerate(tiles):
                for name in C:
                    v = src[name].copy()
                    if name == "a" or (name == "b" and kind == "pairs"):
                        v += t * n
                    elif name == "b":  # wall index: 0 floor, 1-4 outer planes, 5.. x plates, then z plates
                        v[w0 == 1] = 1 if a == 0 else 5 + a - 1
                        v[w0 == 2] = 2 if a == K - 1 else 5 + a
                        v[w0 == 3] = 3 if b == 0 else 5 + K - 1 + b - 1
                        v[w0 == 4] = 4 if b == K - 1 else 5 + K - 1 + b
                    cols[name].append(v)
            for name in C:
                gk.create_dataset(name, data=np.concatenate(cols[name]).astype(C[name].dtype))
                copy_attrs(C[name], gk[name])
    return n * K * K


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)


def write_config(cfg, L, K, pk_out, out):
    W = K * L
    lo, hi = cfg["domain"]["lo"], cfg["domain"]["hi"]
    dom = {"lo": lo, "hi": [W + (hi[0] - L), hi[1], W + (hi[2] - L)]}
    ytop = float(hi[1])
    walls = [dict(w) for w in cfg["walls"]]
    walls[2]["point"] = [W, 0.0, 0.0]
    walls[4]["point"] = [0.0, 0.0, W]
    mat = walls[0]["material"]
    for a in range(1, K):
        walls.append({"name": f"x{a}", "type": "plate", "center": [a * L, 0.5 * ytop, 0.5 * W],
                      "axis_u": [0.0, 1.0, 0.0], "half_u": 0.5 * ytop, "axis_v": [0.0, 0.0, 1.0],
                      "half_v": 0.5 * W, "material": mat})
    for b in range(1, K):
        walls.append({"name": f"z{b}", "type": "plate", "center": [0.5 * W, 0.5 * ytop, b * L],
                      "axis_u": [0.0, 1.0, 0.0], "half_u": 0.5 * ytop, "axis_v": [1.0, 0.0, 0.0],
                      "half_v": 0.5 * W, "material": mat})
    fill_mat = cfg["particles"]["fill"]["material"]
    lines = [f"# {K} x {K} copies of {cfg['_packing']}, written by scripts/tile_packing.py"]
    for sec in ("run", "time", "physics", "contact", "damping", "stability"):
        if sec in cfg:
            lines.append(f"[{sec}]")
            for k, v in cfg[sec].items():
                if not isinstance(v, dict):
                    lines.append(f"{k} = {toml_value(v)}")
    lines.append("[domain]")
    lines += [f"{k} = {toml_value(v)}" for k, v in dom.items()]
    for m in cfg["materials"]:
        lines.append("[[materials]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in m.items()]
    for w in walls:
        lines.append("[[walls]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in w.items()]
    lines += ["[particles]", f"from_packing = {toml_value(os.path.abspath(pk_out))}",
              f"packing_material = {toml_value(fill_mat)}"]
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__.strip().splitlines()[2])
    cfg_path, pk_in, K, out_dir = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    if K < 1:
        sys.exit("tile_packing: K must be >= 1")
    with open(cfg_path, "rb") as f:
        cfg = tomllib.load(f)
    if cfg.get("run", {}).get("dimension") != 3:
        sys.exit("tile_packing: CONFIG is not a 3D run")
    cfg["_packing"] = os.path.basename(pk_in)
    L = box_side(cfg)
    os.makedirs(out_dir, exist_ok=True)
    pk_out = os.path.join(out_dir, "packing.h5")
    n = tile(pk_in, pk_out, L, K)
    write_config(cfg, L, K, pk_out, os.path.join(out_dir, "config.toml"))
    print(f"{n} particles in {out_dir}")


if __name__ == "__main__":
    main()
