"""Command line of the labelling service.

    python -m eps_torchrl.labelling serve --db runs/labels.sqlite [--domain d1] [--port 8765]
    python -m eps_torchrl.labelling import --db runs/labels.sqlite --dataset prefs.npz --domain d1
    python -m eps_torchrl.labelling export --db runs/labels.sqlite --out prefs.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from eps_torchrl.envs.domains import load_layout
from eps_torchrl.labelling.clips import domain_png, navigation_clips
from eps_torchrl.labelling.server import LabellingServer
from eps_torchrl.labelling.store import LabelError, LabelStore
from eps_torchrl.preferences.dataset import PreferenceDataError, PreferenceDataset


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eps_torchrl.labelling", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="serve the database's pairs to labellers")
    serve.add_argument("--db", required=True, type=Path)
    serve.add_argument("--domain", help="layout under the clips (default: the one the database names)")
    serve.add_argument("--host", default="127.0.0.1", help="interface (default: this machine only)")
    serve.add_argument("--port", type=int, default=8765, help="TCP port (0: any free port)")
    serve.add_argument("--token", help="session token (default: a fresh random one)")
    serve.add_argument("--answers-per-pair", type=int, default=1)
    imp = sub.add_parser("import", help="add a PreferenceDataset's pairs (and answers) to a database")
    imp.add_argument("--db", required=True, type=Path)
    imp.add_argument("--dataset", required=True, type=Path)
    imp.add_argument("--domain", required=True)
    imp.add_argument("--pairs-only", action="store_true", help="import the pairs as open, not their answers")
    exp = sub.add_parser("export", help="write every answer in a database as a PreferenceDataset")
    exp.add_argument("--db", required=True, type=Path)
    exp.add_argument("--out", required=True, type=Path)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    existed = args.db.exists()
    try:
        if args.command != "import" and not args.db.is_file():
            raise LabelError(f"label database {str(args.db)!r} does not exist")
        if args.command == "import":  # everything checked before the database is touched
            dataset = PreferenceDataset.load(args.dataset)
            layout = load_layout(args.domain)
            clips = navigation_clips(dataset.pairs, layout.size)
        store = LabelStore(args.db, **({"answers_per_pair": args.answers_per_pair}
                                       if args.command == "serve" else {}))
        if args.command == "serve":
            domain = args.domain or store.meta("domain")
            background = domain_png(load_layout(domain)) if domain else None
            server = LabellingServer(store, background, host=args.host, port=args.port, token=args.token)
            print(f"labelling service: open {server.url}", flush=True)
            try:
                server.serve_forever()
            except KeyboardInterrupt:
                pass
        elif args.command == "import":
            ids = store.import_dataset(dataset, clips, with_answers=not args.pairs_only,
                                       meta={"domain": args.domain})
            print(f"imported {len(ids)} pairs into {args.db}")
        else:
            dataset = store.to_dataset()
            if len(dataset) == 0:
                raise LabelError(f"{str(args.db)!r} holds no answers yet; nothing to export")
            dataset.save(args.out)
            print(f"exported {len(dataset)} answers to {args.out}")
    except (LabelError, PreferenceDataError, ValueError) as err:
        if args.command == "import" and not existed:  # a refused import leaves no empty database
            for suffix in ("", "-wal", "-shm"):
                Path(f"{args.db}{suffix}").unlink(missing_ok=True)
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
