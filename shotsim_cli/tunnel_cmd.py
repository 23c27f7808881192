"""`shotsim tunnel`: write a synthetic tunnel mesh (planner.tunnel.make_tunnel, docs/design.md §10);
--json: what was written as one JSON object on stdout."""
from __future__ import annotations

import os

from shotsim_cli import output


def add_arguments(p) -> None:
    from planner.tunnel import PROFILES

    p.add_argument("--out", required=True, metavar="FILE",
                   help="mesh file to write; the format follows the extension: .ply, .stl, .obj or .off")
    p.add_argument("--profile", default="czech-single-160", choices=list(PROFILES),
                   help="cross-section profile (default: %(default)s)")
    p.add_argument("--length", type=float, default=8.0, metavar="M",
                   help="tunnel length, m; y runs from -M/2 to M/2 (default: %(default)s)")
    p.add_argument("--face-area-cm2", type=float, default=9.0, metavar="A",
                   help="target wall triangle area, cm² (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="overbreak relief seed (default: %(default)s)")
    output.add_json_argument(p, "what was written (out, faces, vertices, face areas, profile, length_m, seed)")


def run(args) -> int:
    from planner.mesh_io import FORMATS, MeshError, save_mesh
    from planner.tunnel import make_tunnel

    path = args.out
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in FORMATS:
        raise MeshError(f"{os.path.basename(path) or path}: unsupported mesh format {ext!r} "
                        f"(use {', '.join('.' + f for f in FORMATS)})")
    if os.path.isdir(path):
        raise IsADirectoryError(21, "is a directory, not a mesh file name", path)
    mesh = make_tunnel(args.profile, args.length, args.face_area_cm2, args.seed)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    save_mesh(mesh, path)
    nf, nv = len(mesh.faces), len(mesh.vertices)
    areas = mesh.area_faces
    n_wall = int(mesh.metadata.get("n_wall_faces", nf))
    if args.json:
        output.emit_json({"out": os.path.abspath(path), "faces": nf, "vertices": nv,
                          "face_area_cm2_mean": float(areas.mean() * 1e4),
                          "wall_face_area_cm2_mean": float(areas[:n_wall].mean() * 1e4), "wall_faces": n_wall,
                          "profile": args.profile, "length_m": args.length, "seed": args.seed})
        return 0
    print(f"wrote {path}: {nf} faces, {nv} vertices, mean face area {areas.mean() * 1e4:.2f} cm² "
          f"(wall {areas[:n_wall].mean() * 1e4:.2f} cm²); {args.profile}, {args.length:g} m, seed {args.seed}")
    return 0
