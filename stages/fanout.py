"""The command line of a fanned-out stage (pipeline/shards.py): ``--shard K`` runs one shard,
``--merge`` merges the shards, neither runs every shard and then the merge in one process."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from pipeline.shards import FanoutConfig
from stages.config import load_section


def add_fanout_arguments(parser: argparse.ArgumentParser, shard_help: str, merge_help: str) -> None:
    """``--shard K`` / ``--merge`` (mutually exclusive) on a stage's parser."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--shard", type=int, default=None, help=shard_help)
    mode.add_argument("--merge", action="store_true", help=merge_help)


def run_fanout(args: argparse.Namespace, params: dict[str, Any], run_shard: Callable[[int], Any],
               merge: Callable[[], Any]) -> None:  # fmt: skip
    """What ``args`` asks for: one shard, the merge, or (neither) every shard of ``fanout.shards`` and
    then the merge."""
    if args.shard is not None:
        run_shard(args.shard)
        return
    if not args.merge:
        for k in load_section(params, "fanout", FanoutConfig).shards:
            run_shard(k)
    merge()
