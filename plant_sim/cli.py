"""``plant-sim``: simulated plants behind their ADC/DAC on a CAN bus, and the SYNC producer.

The model comes from a gain-set document: ``design.plant_model`` (the true plant; falling
back to ``design.model``), keys A, B, C, dt; the converters from ``io.adc`` / ``io.dac``.
One plant per node: ``--gainset`` repeated (each its own node), or one gain set replicated
over ``--nodes 1,2,3,4``. ``--model sopdt|PATH.toml`` sets the plant instead, independently of any
gain set (:mod:`plant_sim.model_args`; then ``--gainset`` is optional). Prints one JSON summary
line on stdout at the end: ``{"plant_sim": {"mode", "nodes", "stats", "y_final", "plant"}}``. Errors: ``error: ...`` (one line) on stderr,
exit 2; flag values that could hang or break the node are refused before it starts (:func:`check_args`).
A plant that diverges out of the float range ends the run with exit 1.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import sys
import threading

from contract.errors import ContractError
from contract.gainset import load
from contract.scaling import Converter
from fieldbus.can_bus import BusConfigError, log_listeners, open_bus
from fieldbus.cliargs import add_bus_args, error, json_text, stdout_gone
from fieldbus.cliinput import INT32_MAX, input_file, integer, name, number, output_file, seconds
from fieldbus.signals import stop_on_signals

from .model_args import add_model_args, check_model_flags, check_period, converters, describe, plant_model
from .node import PlantNode
from .plant import LinearPlant, PlantIO


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plant-sim", description="Simulated plant I/O node(s) on CAN.")
    p.add_argument("--gainset", metavar="FILE", action="append", default=[],
                   help="gain-set JSON with design.plant_model (repeatable: one plant per file's node); "
                        "required unless --model is given")
    p.add_argument("--nodes", default=None, metavar="N,N,..",
                   help="node ids (one gain set: replicated over them; several: one id per file)")
    p.add_argument("--plant-model", choices=("true", "design"), default="true",
                   help="simulate design.plant_model ('true', default; falls back to design.model) or design.model")
    p.add_argument("--noise", type=float, default=0.0, metavar="STD", help="Gaussian measurement noise std")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="noise seed (every plant: the same seed)")
    p.add_argument("--disturbance", action="append", default=[], metavar="SAMPLE:VALUE",
                   help="input load step from SAMPLE on (repeatable)")
    p.add_argument("--steps", type=int, default=100, metavar="N", help="samples to run (default 100)")
    p.add_argument("--period", type=float, default=None, metavar="SECONDS",
                   help="real time: SYNC every SECONDS (default: lockstep, as fast as the DACs come)")
    p.add_argument("--dac-timeout", type=float, default=1.0, metavar="S",
                   help="lockstep: seconds to wait for every DAC of a sample (default 1)")
    p.add_argument("--no-sync", action="store_true", help="another node produces SYNC: follow it")
    add_bus_args(p)
    p.add_argument("--log", metavar="FILE", default=None, help="log frames with can.Logger (.asc, .blf, .log, .csv)")
    add_model_args(p)
    return p


def plant_from_doc(doc: dict, which: str = "true", source: str = "gain set") -> LinearPlant:
    """The plant of a gain-set document's design record (A, B, C; dt is informative only)."""
    design = doc.get("design") if isinstance(doc.get("design"), dict) else {}
    keys = ("plant_model", "model") if which == "true" else ("model",)
    model = next((design[k] for k in keys if isinstance(design.get(k), dict)), None)
    if model is None:
        raise ContractError(f"{source}: expected design.{' or design.'.join(keys)} with A, B, C, dt, found none")
    try:
        return LinearPlant(model["A"], model["B"], model["C"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ContractError(f"{source}: design model: expected A (n,n), B (n), C (n), found {exc}"[:200]) from None


def parse_disturbance(specs) -> list:
    """``SAMPLE:VALUE`` texts as [(sample, value)] (a sample the chip can count to, a finite value)."""
    out = []
    for spec in specs:
        sample, _, value = spec.partition(":")
        try:
            l, d = int(sample), float(value)
        except ValueError:
            l, d = -1, math.nan
        if not 0 <= l <= INT32_MAX or not math.isfinite(d):
            raise ContractError(f"--disturbance: expected SAMPLE:VALUE (e.g. 20:0.5), found {spec!r} "
                                f"(SAMPLE 0..{INT32_MAX}, VALUE a finite number)")
        out.append((l, d))
    return out


def parse_nodes(text, count: int) -> list | None:
    if text is None:
        return None
    try:
        nodes = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ContractError(f"--nodes: expected comma-separated integers, found {text!r}") from None
    if count > 1 and len(nodes) != count:
        raise ContractError(f"--nodes: expected {count} ids (one per --gainset), found {len(nodes)}")
    if len(set(nodes)) != len(nodes) or not nodes:
        raise ContractError(f"--nodes: expected distinct node ids, found {text!r}")
    return nodes


def build_plants(args, model=None) -> dict:
    """node id -> PlantIO, from the gain-set files (or the converter flags) and the flags; ``model``
    (a :class:`plant_sim.model_args.PlantModel`, from ``--model``) replaces every gain set's plant."""
    disturbance = parse_disturbance(args.disturbance)
    if not args.gainset:
        adc, dac = converters(args)
        check_against_span(args.noise, disturbance, adc, dac)
        return {n: PlantIO(LinearPlant(model.A, model.B, model.C), adc, dac, noise_std=args.noise, seed=args.seed,
                           disturbance=disturbance) for n in parse_nodes(args.nodes or "1", 1)}
    sets = [load(path) for path in args.gainset]
    nodes = parse_nodes(args.nodes, len(sets))
    pairs = list(zip(nodes, sets * len(nodes) if len(sets) == 1 else sets)) if nodes else [(g.node, g) for g in sets]
    if len({n for n, _ in pairs}) != len(pairs):
        raise ContractError(f"plant-sim: expected one gain set per node, found nodes {[n for n, _ in pairs]}")
    plants = {}
    for (node, gs), path in zip(pairs, args.gainset * len(pairs)):
        io_doc = gs.doc["io"]
        adc = Converter(**{k: io_doc["adc"][k] for k in ("bits", "lsb", "zero")})
        dac = Converter(**{k: io_doc["dac"][k] for k in ("bits", "lsb", "zero")})
        plant = plant_from_doc(gs.doc, args.plant_model, source=str(path)) if model is None else \
            LinearPlant(model.A, model.B, model.C)
        check_against_span(args.noise, disturbance, adc, dac)
        plants[node] = PlantIO(plant, adc, dac, noise_std=args.noise, seed=args.seed, disturbance=disturbance)
    return plants


def check_args(args) -> None:
    """Refuse flag values that could hang or break the node (``ValueError``, one line) before it starts."""
    integer(args.steps, "--steps", 1)
    if args.period is not None:
        seconds(args.period, "--period")
    seconds(args.dac_timeout, "--dac-timeout")
    number(args.noise, "--noise", 0.0)
    integer(args.seed, "--seed", 0, 2**64 - 1)
    name(args.interface, "-i/--interface")
    name(args.channel, "-c/--channel")
    for path in args.gainset:
        input_file(path, "--gainset")
    check_model_flags(args)
    if args.model not in (None, "sopdt"):
        input_file(args.model, "--model")
    output_file(args.log, "--log")


def check_against_span(noise: float, disturbance, adc: Converter, dac: Converter) -> None:
    """A noise std above the ADC's span only saturates it; no DAC output can offset a load above its span."""
    number(noise, "--noise (a std within the ADC span)", 0.0, adc.hi - adc.lo)
    for _, d in disturbance:
        number(d, "--disturbance VALUE (a load within the DAC span)", -(dac.hi - dac.lo), dac.hi - dac.lo)


def main(argv=None) -> int:
    try:
        return run(build_parser().parse_args(argv))
    except BrokenPipeError:                 # the summary's reader went away (| head): quietly
        return stdout_gone()


def run(args) -> int:
    """Run the plant node(s) the parsed flags describe; print the summary line (the exit status)."""
    stop = threading.Event()
    try:
        check_args(args)
        model = plant_model(args)
        check_period(args.period, model)
        plants = build_plants(args, model)
        with contextlib.ExitStack() as stack:
            stack.enter_context(stop_on_signals(stop))     # first: a SIGTERM from here on ends cleanly
            bus = stack.enter_context(open_bus(args.interface, args.channel))
            listeners = log_listeners(stack, args.log)
            node = PlantNode(bus, plants, listeners=listeners)
            if args.no_sync:
                mode = "follow"
                node.follow(args.steps, dac_timeout_s=args.dac_timeout, stop=stop)
            elif args.period is not None:
                mode = "realtime"
                node.realtime(args.steps, args.period, stop=stop)
            else:
                mode = "lockstep"
                node.lockstep(args.steps, dac_timeout_s=args.dac_timeout, stop=stop)
    except (ContractError, BusConfigError, OSError, ValueError) as exc:
        return error(exc)
    except OverflowError:       # a diverging plant: its output left the float range
        return error("plant-sim: the simulated plant diverged (its output left the float range)", 1)
    y_final = {n: io.plant.output() for n, io in plants.items()}
    print(json_text({"plant_sim": {"mode": mode, "nodes": sorted(plants), "stats": node.stats,
                                    "y_final": y_final, "plant": describe(args, model)}}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
