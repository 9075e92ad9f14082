"""`prior sim export-mjcf` and `prior sim snapshot`."""

from __future__ import annotations

from pathlib import Path

from prior_cli.common import add_preset_args, load_config

SENSOR_PRESET = "perceptive"  # depth and every terrain type: what a tile or a depth snapshot needs


def register(sub) -> None:
    p = sub.add_parser("sim", help="the simulation: export the model, snapshot its sensors")
    s = p.add_subparsers(dest="sim_command", required=True)
    e = s.add_parser("export-mjcf", help="write the Z1 (optionally on a terrain tile) as plain MJCF")
    e.add_argument("--out", required=True)
    e.add_argument("--terrain", default=None, help="terrain type of the tile to include (e.g. pyramid_stairs)")
    e.add_argument("--level", type=int, default=5, help="difficulty row of that tile")
    add_preset_args(e, default=SENSOR_PRESET)
    e.set_defaults(func=cmd_export)
    n = s.add_parser("snapshot", help="PNGs of a depth frame, a height scan and the terrain grid")
    n.add_argument("--out", required=True)
    n.add_argument("--terrain", default="pyramid_stairs")
    n.add_argument("--level", type=int, default=6)
    add_preset_args(n, default=SENSOR_PRESET)
    n.set_defaults(func=cmd_snapshot)


def cmd_export(args) -> int:
    import mujoco

    from prior_common.robot import z1
    from prior_common.terrain.grid import TerrainGrid

    cfg = load_config(args)
    spec = z1.build_spec(kp=cfg.robot.kp, kd=cfg.robot.kd, kp_overrides=cfg.robot.kp_overrides,
                         kd_overrides=cfg.robot.kd_overrides)
    floor = spec.worldbody.add_geom()
    floor.name, floor.type, floor.size = "floor", mujoco.mjtGeom.mjGEOM_PLANE, [0, 0, 1]
    if args.terrain:
        grid = TerrainGrid(cfg.terrain)
        col = grid.columns_of[args.terrain][0]
        tile = grid.tile(min(args.level, grid.rows - 1), col)
        for k in range(tile.n_boxes):
            g = spec.worldbody.add_geom()
            g.name, g.type = f"terrain_box_{k}", mujoco.mjtGeom.mjGEOM_BOX
            g.pos, g.size = list(tile.box_pos[k]), list(tile.box_size[k])
        spec.body("pelvis").pos = [0, 0, z1.STANDING_BASE_HEIGHT + tile.spawn_z]
    z1.export_mjcf(args.out, spec)
    print(f"wrote {args.out}")
    return 0


def cmd_snapshot(args) -> int:
    from prior_common.env.snapshot import write_snapshot

    cfg = load_config(args)
    for path in write_snapshot(cfg, Path(args.out), args.terrain, args.level):
        print(f"wrote {path}")
    return 0
