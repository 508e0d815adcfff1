"""The campaign's child processes (``python -m faults.child COMMAND ...``), killed by the rows that start them.

``hold --port P``          open a Zenoh session on the default arrangement (so it holds port P), print ``ready``
``push --port P --node N --doc FILE``   push a gain set; print ``sent`` right after the put, ``ack ...`` on its ack
``store --path P --docs FILE``          save the documents of FILE (a JSON list) to the store at P, round and
                                        round; print ``ready`` before the first
"""
from __future__ import annotations

import argparse
import json
import sys
import time


def hold(args) -> int:
    from fieldbus.zenoh_session import open_session
    with open_session(port=args.port):
        print("ready", flush=True)
        while True:
            time.sleep(3600)


def push(args) -> int:
    from fieldbus.zenoh_session import open_session
    from supervisor.link import send_gainset
    with open(args.doc) as fh:
        doc = json.load(fh)
    with open_session(port=args.port) as session:
        p = send_gainset(session, args.node, doc, match_timeout_s=args.timeout)
        print(f"sent {p.request}", flush=True)
        ack = p.wait(args.timeout)
        p.close()
    print(f"ack {json.dumps(ack)}", flush=True)
    return 0 if ack and ack.get("ok") else 1


def store(args) -> int:
    from local_unit.store import Store
    with open(args.docs) as fh:
        docs = json.load(fh)
    st = Store(args.path)
    print("ready", flush=True)
    while True:
        for doc in docs:
            st.save(doc)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m faults.child")
    sub = p.add_subparsers(dest="command", required=True)
    h = sub.add_parser("hold")
    h.add_argument("--port", type=int, required=True)
    q = sub.add_parser("push")
    q.add_argument("--port", type=int, required=True)
    q.add_argument("--node", type=int, default=1)
    q.add_argument("--doc", required=True)
    q.add_argument("--timeout", type=float, default=10.0)
    s = sub.add_parser("store")
    s.add_argument("--path", required=True)
    s.add_argument("--docs", required=True)
    args = p.parse_args(argv)
    return {"hold": hold, "push": push, "store": store}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
