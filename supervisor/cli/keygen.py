"""``supervisor keygen``: write a new HMAC key to the default key file (or ``--output``).

Every process on the host uses the default key when it is there: ``supervisor design``
and ``push`` sign with it, ``local-unit`` accepts only sets signed with it
(:mod:`fieldbus.keyfile`, ``docs/security.md``). Exit status: 0 when written; 1 when a key
is already there (``--force`` replaces it); 2 for a path that cannot be used.
"""
from __future__ import annotations

import argparse
import os
import sys

from fieldbus.keyfile import KEY_ENV, KeyFileError, generate

from .common import error, subcommand_main


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("keygen", help="write a new HMAC key (0600) for signing gain sets",
                       description="Write 32 random bytes as hex to the default key file "
                                   f"(${KEY_ENV}, else $XDG_CONFIG_HOME/modal-pid/key, else "
                                   "~/.config/modal-pid/key), which every process then uses.")
    p.add_argument("-o", "--output", metavar="PATH", default=None,
                   help="write the key to PATH instead (then pass PATH as --key-file)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing key (units with the old one then refuse new sets)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if args.output is not None and not args.output.strip():
        return error("--output: expected a file path, found ''")
    try:
        path = generate(args.output, force=args.force)
    except FileExistsError as exc:
        return error(exc, 1)
    except KeyFileError as exc:
        return error(exc)
    print(f"wrote a new key to {os.fspath(path)} (mode 0600)")
    if args.output is None:
        print("supervisor design/push on this host now sign with it and local-unit checks with it; "
              "copy it (0600) to the same path on every unit's host", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return subcommand_main("keygen", argv)


if __name__ == "__main__":
    sys.exit(main())
