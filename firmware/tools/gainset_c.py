"""Write a gain-set document (contract/gainset.py, JSON) as the C initialiser of firmware/include/gainset.h.

    python3 tools/gainset_c.py [--setpoint-q INT] [--out FILE] [DOC.json]

Without a document the image has no gain set (``gainset_default`` is NULL). The document is
read as JSON only (standard library): check it with ``contract.gainset.parse`` first; the
integer fields are copied, nothing is computed. ``--out`` rewrites FILE only when it changes.
"""
from __future__ import annotations

import argparse
import json
import sys


def _ints(values) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def c_source(doc: dict | None, setpoint_q: int) -> str:
    head = ['#include "gainset.h"', "", f"const int64_t setpoint_default = {int(setpoint_q)}LL;"]
    if doc is None:
        return "\n".join(head + ["const gainset_t *const gainset_default = 0;", ""])
    io = doc["io"]
    flat_a = [v for row in doc["A"]["q"] for v in row]
    fields = [
        (".version", f"{int(doc['version'])}ULL"),
        (".q", _ints([v for k in "BCFK" for v in doc[k]["q"]] + flat_a)),       # packed for n (gainset.h)
        (".adc_zero", io["adc"]["zero"]), (".dac_zero", io["dac"]["zero"]), (".u_min", io["u_min_counts"]),
        (".u_max", io["u_max_counts"]), (".u_safe", io["u_safe_counts"]), (".node", doc["node"]), (".n", doc["n"]),
        (".sA", doc["A"]["shift"]), (".sB", doc["B"]["shift"]), (".sC", doc["C"]["shift"]),
        (".sF", doc["F"]["shift"]), (".sK", doc["K"]["shift"]), (".sX", doc["q_format"]["x"]),
        (".sU", doc["q_format"]["u"]), (".adc_bits", io["adc"]["bits"]), (".dac_bits", io["dac"]["bits"]),
    ]
    body = ",\n".join(f"    {k} = {v}" for k, v in fields)
    return "\n".join(head + [f"/* {doc.get('checksum', '')} */",
                             "static const gainset_t gs = {", body, "};",
                             "const gainset_t *const gainset_default = &gs;", ""])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="gainset_c.py", description=__doc__.splitlines()[0])
    p.add_argument("doc", nargs="?", help="gain-set document (JSON); none: no gain set")
    p.add_argument("--setpoint-q", type=int, default=0, help="set-point, ADC counts from zero in Q16 (contract.scaling.setpoint_q)")
    p.add_argument("--out", help="file to (re)write when its content changes (default: stdout)")
    args = p.parse_args(argv)
    doc = None
    if args.doc:
        try:
            with open(args.doc, encoding="utf-8") as fh:
                doc = json.load(fh)
        except (OSError, ValueError) as exc:
            print(f"gainset_c.py: error: {args.doc}: expected a gain-set JSON document, found {exc}", file=sys.stderr)
            return 2
    text = c_source(doc, args.setpoint_q)
    if not args.out:
        sys.stdout.write(text)
        return 0
    try:
        with open(args.out, encoding="utf-8") as fh:
            if fh.read() == text:
                return 0
    except OSError:
        pass
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
