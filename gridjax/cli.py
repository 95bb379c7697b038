"""The ``gridjax`` command line. The only module that reads argv or prints for a person."""

from __future__ import annotations

import argparse
import sys

import gridjax


def _map(args) -> int:
    import jax

    from gridjax import maps

    grid = maps.random_map(jax.random.key(args.seed), args.height, args.width, args.density,
                           generator=args.generator)
    print(maps.to_text(grid))
    print(f"optimal distance: {int(maps.optimal_distance(grid))} moves")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gridjax", description="Tabular reinforcement learning on gridworlds, in JAX.")
    parser.add_argument("--version", action="version", version=f"gridjax {gridjax.__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    draw = commands.add_parser("map", help="draw a random map and print it",
                               description="Draw a random map (thesis A.2.2) and print it "
                                           "with its optimal start-to-goal distance.")
    draw.add_argument("--height", type=int, default=16)
    draw.add_argument("--width", type=int, default=16)
    draw.add_argument("--density", type=float, default=0.2)
    draw.add_argument("--generator", choices=gridjax.maps.GENERATORS, default="blob")
    draw.add_argument("--seed", type=int, default=0)
    draw.set_defaults(run=_map)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as error:
        print(f"gridjax: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
