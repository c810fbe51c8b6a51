"""Command line: ``python -m otd_gym <command> ...`` (installed as ``otd-gym``).

Commands::

    evaluate   run an agent (baseline name or trained-model path) on an env, print a
               table and the agent beside --baseline (default otd) on the same env and
               seeds, optionally write JSON (--json), figures (--plot) and the first
               episode step by step as CSV (--trace)
    reproduce-paper
               the paper's Table 3 and figures into --out DIR (default docs/paper)
    scenarios  every standard manoeuvre, road, fault, cycle and built-in route with every
               agent: one table (Markdown + JSON) and the figures into --out DIR (default
               docs/scenarios)

Each command is a ``_add_<name>(subparsers)`` that registers its parser and sets
``func``; add more (scenarios, ...) the same way in :func:`build_parser`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and a pointer to ``--help``), not a
    usage block above the message."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} < 1; allowed: an integer >= 1")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer; allowed: an integer >= 0") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} < 0; allowed: an integer >= 0 (Gymnasium seeds are "
                                         "non-negative)")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


# -- evaluate ------------------------------------------------------------------------------
def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate an agent on an env",
        description="Run an agent on an env for some episodes; print the metrics table and "
                    "optionally write JSON, time-series figures and a step-by-step CSV trace.",
        epilog="example: python -m otd_gym evaluate --agent even --env otd_gym/EVLaneChange-v0 "
               "--env-kwargs mu=0.55 --json out.json --plot figs --trace trace.csv",
    )
    p.add_argument("--agent", required=True,
                   help="a registered agent name (otd, even, fwd, rwd, otd-exact, ...) or the path of a "
                        "trained model (model.zip or its run directory)")
    p.add_argument("--agent-kwargs", nargs="*", action="extend", default=[], metavar="K=V",
                   help="keywords of the agent, read like --env-kwargs (e.g. w=0.3 for otd); an unknown "
                        "keyword is an error that lists the allowed ones")
    p.add_argument("--allow-env-mismatch", action="store_true",
                   help="evaluate a trained model on another env than the one in its config.json "
                        "(warns; without this flag it is an error)")
    p.add_argument("--env", required=True, metavar="ID",
                   help="env id, e.g. otd_gym/EVCycle-v0 or otd_gym/EVLaneChange-v0")
    p.add_argument("--env-kwargs", nargs="*", action="extend", default=[], metavar="K=V",
                   help="env keywords; each value is read as JSON where it parses (0.55, false, "
                        "null, [0.8,0.8,0.5,0.5]) and as a string otherwise")
    p.add_argument("--episodes", type=_positive_int, default=1, metavar="N",
                   help="number of episodes (default 1)")
    p.add_argument("--seed", type=_seed, default=0, metavar="S",
                   help="seed of the first episode, >= 0; episode i uses S + i (default 0)")
    p.add_argument("--baseline", nargs="+", action="extend", default=None, metavar="NAME",
                   help="agents run on the same env, kwargs and seeds and shown beside the agent in one "
                        "table: registered names or model paths, space- or comma-separated (default otd; "
                        "none: the agent alone)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the result as JSON")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR",
                   help="write time-series figures (PNG) of every episode into DIR")
    p.add_argument("--trace", type=Path, default=None, metavar="FILE.csv",
                   help="write the first episode (seed S; one file, as one agent is evaluated) step by step "
                        "as CSV: a header of the info dict's scalar keys in the env's order (time_s, "
                        "speed_mps, ...), the per-wheel vectors as _fl/_fr/_rl/_rr columns, reward_<term>, "
                        "reward and action_fl..action_rr; one row per control step from the reset (time 0) "
                        "to the last step; floats at full precision, booleans 0/1. The folder must exist; "
                        "the file is written under a temporary name there and renamed when the episode ends")
    _progress_flags(p, None, "always show the progress bar (default: only when stderr is a terminal)")
    p.set_defaults(func=_cmd_evaluate, parser=p)


def _progress_flags(p: argparse.ArgumentParser, default: bool | None, on_help: str) -> None:
    """``--progress`` / ``--no-progress`` (mutually exclusive) with the given default."""
    prog = p.add_mutually_exclusive_group()
    prog.add_argument("--progress", dest="progress", action="store_const", const=True, default=default,
                      help=on_help)
    prog.add_argument("--no-progress", dest="progress", action="store_const", const=False,
                      help="never show the progress bar")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from otd_gym.evaluate import (
        ConfigError,
        check_trace_path,
        evaluate,
        format_comparison,
        format_table,
        parse_env_kwargs,
        plot_result,
        to_jsonable,
    )

    parser: argparse.ArgumentParser = args.parser
    try:
        env_kwargs = parse_env_kwargs(args.env_kwargs)
    except ValueError as exc:
        parser.error(f"--env-kwargs: {exc}")
    try:
        agent_kwargs = parse_env_kwargs(args.agent_kwargs)
    except ValueError as exc:
        parser.error(f"--agent-kwargs: {str(exc).replace('env kwarg', 'agent kwarg')}")
    if args.allow_env_mismatch:
        if not _is_model(args.agent):
            parser.error(f"--allow-env-mismatch: agent {args.agent!r} is not a trained model; the flag "
                         "applies to model paths only")
        agent_kwargs["allow_env_mismatch"] = True
    if args.trace is not None:
        try:
            check_trace_path(args.trace, "--trace")
        except ConfigError as exc:
            parser.error(str(exc))
    baselines = _baselines(parser, args.baseline, args.agent, agent_has_kwargs=bool(args.agent_kwargs))
    try:
        result = evaluate(args.agent, args.env, env_kwargs, episodes=args.episodes, seed=args.seed,
                          record=args.plot is not None, progress=args.progress, agent_kwargs=agent_kwargs,
                          trace=args.trace)
        others = {b: evaluate(b, args.env, env_kwargs, episodes=args.episodes, seed=args.seed,
                              progress=args.progress) for b in baselines}
    except ConfigError as exc:
        parser.error(str(exc))
    print(format_table(result))
    if others:
        print()
        print(format_comparison([result, *others.values()]))
        result["baselines"] = others
    if args.trace is not None:
        print(f"wrote {args.trace} (episode seed {args.seed})")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(to_jsonable(result), indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    if args.plot is not None:
        paths = plot_result(result, args.plot)
        print(f"wrote {len(paths)} figure(s) to {args.plot}")
    return 0


def _baselines(parser: argparse.ArgumentParser, given: list[str] | None, agent: str,
               agent_has_kwargs: bool = False) -> list[str]:
    """The ``--baseline`` names to run beside ``agent`` (default ``otd``; ``none``: none);
    the agent itself is not run twice (an agent with ``--agent-kwargs`` is another agent
    than the plain baseline of its name: ``--agent dp --agent-kwargs horizon_s=20
    --baseline dp`` runs both)."""
    from otd_gym.agent_registry import allowed_agents, resolves

    names = [n.strip() for item in (given or ["otd"]) for n in item.split(",") if n.strip()]
    if not names:
        parser.error("--baseline: no name given; allowed: registered agents or model paths, or none")
    if "none" in (n.lower() for n in names):
        if len(names) > 1:
            parser.error(f"--baseline: none with other names ({', '.join(names)}); allowed: none alone, or names")
        return []
    out: list[str] = []
    for n in names:
        if not resolves(n):
            parser.error(f"--baseline: {n!r} is neither a registered agent nor a model file; allowed: "
                         f"{allowed_agents()}; or none")
        if (agent_has_kwargs or n.lower() != str(agent).lower()) and n not in out:
            out.append(n)
    return out


def _is_model(agent: str) -> bool:
    from otd_gym.agent_registry import registered_agents

    return agent.lower() not in registered_agents()


# -- reproduce-paper -----------------------------------------------------------------------
def _add_reproduce_paper(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce-paper", help="reproduce the paper's Table 3 and figures",
        description="Run OTD, ED (even) and FWD on the NEDC parts (paper mode: regen=False, "
                    "mu=0.8; and regen=True) and the lane changes on mu 0.8 and 0.55; write "
                    "table3.md, table3.json, the figures and a README into --out.",
        epilog="example: python -m otd_gym reproduce-paper --out docs/paper",
    )
    p.add_argument("--out", type=Path, default=Path("docs/paper"), metavar="DIR",
                   help="output folder (default docs/paper)")
    p.add_argument("--seed", type=_int, default=0, metavar="S", help="reset seed of every run (default 0)")
    _progress_flags(p, True, "show the progress bar over the runs on stderr (default)")
    p.set_defaults(func=_cmd_reproduce_paper, parser=p)


def _cmd_reproduce_paper(args: argparse.Namespace) -> int:
    from otd_gym.reproduce import reproduce, table_markdown

    result = reproduce(args.out, seed=args.seed, progress=args.progress)
    print(table_markdown(result["paper_mode"]))
    t = result["targets"]
    print("targets (whole NEDC, paper mode): " + ", ".join(
        f"{c['name']}: {'PASS' if c['passed'] else 'FAIL'}" for c in t["checks"]))
    print(f"wrote {args.out} in {result['wall_s']:.1f} s")
    return 0


# -- scenarios -----------------------------------------------------------------------------
def _add_scenarios(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenarios", help="run every scenario with every agent",
        description="Run the standard manoeuvres (ISO 3888-1/-2, FMVSS 126 sine with dwell, "
                    "ISO 7401, ISO 4138), split-mu and mu-step roads, motor faults, the drive "
                    "cycles and the built-in routes (EVRoute-v0) with every agent; write "
                    "scenarios.md, scenarios.json and figures/.",
        epilog="example: python -m otd_gym scenarios --agents otd,even,fwd "
               "--cycles-dir ../shared/data/cycles --out docs/scenarios",
    )
    p.add_argument("--agents", default="otd,even,fwd",
                   help="comma-separated baseline names and model paths (default otd,even,fwd)")
    p.add_argument("--out", type=Path, default=Path("docs/scenarios"), metavar="DIR",
                   help="output folder (default docs/scenarios)")
    p.add_argument("--only", default=None, help="comma-separated scenario names (default: all)")
    p.add_argument("--cycles-dir", action="append", default=[], metavar="DIR",
                   help="a folder of cycle CSVs whose cycles are added to the table (repeatable)")
    p.add_argument("--preview", action="store_true",
                   help="every env with the look-ahead observation (preview=True), for every agent: "
                        "what a policy trained with it (the generalist) needs")
    p.add_argument("--allow-env-mismatch", action="store_true",
                   help="run trained models on envs other than the one they were trained on (warns)")
    p.set_defaults(func=_cmd_scenarios, parser=p)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from otd_gym.agent_registry import allowed_agents, resolves
    from otd_gym.scenario_table import markdown, run_table

    parser: argparse.ArgumentParser = args.parser
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    for a in agents:
        if not resolves(a):
            parser.error(f"--agents: {a!r} is neither a registered agent nor a model file; allowed: "
                         f"{allowed_agents()}")
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    command = "python -m otd_gym " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["scenarios"] else \
        f"python -m otd_gym scenarios --agents {args.agents} --out {args.out}"
    try:
        result = run_table(agents, args.out, command, only=only, cycle_dirs=args.cycles_dir,
                           env_kwargs={"preview": True} if args.preview else None,
                           allow_env_mismatch=args.allow_env_mismatch)
    except ValueError as exc:
        parser.error(str(exc))
    print(markdown(result))
    print(f"wrote {args.out} in {result['wall_s']:.1f} s")
    return 0


# -- entry point ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="otd-gym" if Path(sys.argv[0]).name == "otd-gym" else "python -m otd_gym",
        description="Four-in-wheel-motor EV torque-distribution environments: tools.",
    )
    from otd_gym import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=OneLineParser)
    _add_evaluate(sub)
    _add_reproduce_paper(sub)
    _add_scenarios(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
