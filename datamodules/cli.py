"""``gcut3r shards convert | synthetic | info``: build and inspect shard directories."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``gcut3r shards`` (its verbs and their options)."""
    from datamodules.converters.base import list_converters

    parser = argparse.ArgumentParser(prog="gcut3r shards", description=__doc__)
    sub = parser.add_subparsers(dest="verb", required=True)
    c = sub.add_parser("convert", help="convert a processed dataset into shards")
    c.add_argument("--dataset", required=True, choices=list_converters())
    c.add_argument("--root", required=True, help="the dataset's processed root")
    c.add_argument("--out", required=True, help="output directory (shards + index.json)")
    c.add_argument("--split", default="train")
    c.add_argument(
        "--clip-length",
        type=int,
        default=None,
        help="stored frames per clip (video datasets; default: max(24, 6k + 1))",
    )
    c.add_argument("--frame-step", type=int, default=None, help="keep every n-th frame (default: max interval / 8)")
    c.add_argument("--samples-per-shard", type=int, default=32)
    c.add_argument("--workers", type=int, default=1)
    c.add_argument("--max-clips", type=int, default=None)
    c.add_argument("--depth-format", choices=["png16", "npy"], default=None)
    c.add_argument(
        "--overwrite",
        action="store_true",
        help="replace another conversion's shards in --out (only the shards its index names are removed)",
    )
    c.add_argument(
        "--verify",
        action="store_true",
        help="when resuming, compare the SHA-256 of every input file too (not only sizes and mtimes)",
    )
    s = sub.add_parser("synthetic", help="render procedural scenes into shards")
    s.add_argument("--out", required=True)
    s.add_argument("--clips", type=int, default=256)
    s.add_argument("--frames", type=int, default=8, help="frames per clip")
    s.add_argument("--size", default="64x96", help="HxW")
    s.add_argument("--split", default="train")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--samples-per-shard", type=int, default=32)
    s.add_argument("--workers", type=int, default=1)
    s.add_argument(
        "--overwrite", action="store_true", help="replace another conversion's shards in --out (only indexed ones)"
    )
    i = sub.add_parser("info", help="print a shard directory's index (and check it with --verify)")
    i.add_argument("dir")
    i.add_argument(
        "--verify",
        action="store_true",
        help="check every listed shard: present, size, SHA-256, uncompressed, member sizes",
    )
    return parser


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.verb == "convert":
        from datamodules.convert import convert

        index = convert(
            args.dataset, args.root, args.out, split=args.split, clip_length=args.clip_length, frame_step=args.frame_step,
            samples_per_shard=args.samples_per_shard, workers=args.workers, max_clips=args.max_clips, depth_format=args.depth_format,
            overwrite=args.overwrite, verify=args.verify,
        )  # fmt: skip
    elif args.verb == "synthetic":
        from datamodules.synthetic.shards import write_synthetic_shards

        h, w = (int(x) for x in args.size.lower().split("x"))
        index = write_synthetic_shards(
            args.out, args.clips, split=args.split, samples_per_shard=args.samples_per_shard, workers=args.workers,
            frames=args.frames, height=h, width=w, seed=args.seed, overwrite=args.overwrite,
        )  # fmt: skip
    else:
        from datamodules.shards.writer import read_index

        index = read_index(Path(args.dir))
        if index is None:
            print(f"{args.dir}: no index.json (not a gcut3r shard directory)")
            return 2
        if args.verify:
            from datamodules.shards.writer import verify_index

            problems = verify_index(Path(args.dir), checksums=True)
            for problem in problems:
                print(f"{args.dir}: {problem}")
            if problems:
                return 2
            print(
                f"{args.dir}: {len(index['shards'])} shards match index.json (presence, size, SHA-256, plain tar, member sizes)"
            )
    print(
        json.dumps({k: v for k, v in index.items() if k != "shards"} | {"num_shards": len(index["shards"])}, indent=1)
    )
    return 0
