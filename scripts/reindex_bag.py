#!/usr/bin/env python3
"""Recover a bag whose recorder was killed: write its complete chunks as a new, whole bag.

  scripts/reindex_bag.py runs/bag [--out runs/bag_recovered]

A recorder stopped by SIGINT/SIGTERM closes its bag itself. One killed (SIGKILL, power
loss) leaves an MCAP file with no footer and no metadata.yaml; everything up to its last
complete chunk (about 1 MiB of messages) is recovered, the chunk still in memory is lost.
The original folder is left untouched.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.reporting.bag_recovery import BagRecoveryError, recover_bag


@dataclass(frozen=True)
class ReindexOptions:
    """The command line."""

    bag: str = parameter("", "bag folder (or .mcap file) to recover", flag="bag")
    out: str | None = parameter(None, "folder of the recovered bag (default: BAG_recovered)")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(ReindexOptions, argv, "reindex_bag.py", __doc__)
    bag = Path(args.bag)
    out = (
        Path(args.out) if args.out else bag.with_name(bag.name.removesuffix(".mcap") + "_recovered")
    )
    try:
        content = recover_bag(bag, out)
    except (BagRecoveryError, OSError) as error:
        print(f"reindex_bag.py: error: {error}", file=sys.stderr)
        return 2
    print(
        f"recovered {len(content.messages)} messages on {len(content.channels)} topics "
        f"from {content.complete_chunks} complete chunks into {out} "
        f"({content.bytes_dropped} bytes of an unfinished chunk dropped)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
