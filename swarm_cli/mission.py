"""``swarm mission start|status|abort|list|log``: the REST API from a shell (httpx).

The API's address comes from ``--api URL`` or $SWARM_API_URL (default
http://127.0.0.1:8000), the token from $SWARM_API_TOKEN or ``--token-file``.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mission", help="start, watch and abort missions over the REST API")
    p.add_argument("--api", metavar="URL", help="the API (default $SWARM_API_URL or :8000)")
    p.add_argument("--token-file", metavar="FILE", help="bearer token (else $SWARM_API_TOKEN)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    start = verbs.add_parser("start", help="launch a mission: A to B, or along a path")
    start.add_argument("--scenario", default="case2", help="parameters and obstacles (case2)")
    start.add_argument("--north", type=float, metavar="M", help="goal north of home, m")
    start.add_argument("--east", type=float, metavar="M", help="goal east of home, m")
    start.add_argument("--alt", type=float, metavar="M", help="goal altitude above home, m")
    start.add_argument(
        "--path",
        nargs="+",
        metavar="N,E[,ALT[,SPEED[,LOITER]]]",
        help="fly a path instead: waypoints as metres north and east of home, altitude above "
        "home (default the take-off altitude), the leg's speed m/s and a hold time s "
        "(e.g. --path 0,120 60,120,15,2 60,60,,,5)",
    )
    start.add_argument(
        "--cruise", type=float, metavar="M/S", help="a path's speed where a leg gives none"
    )
    start.add_argument(
        "--plan",
        metavar="FILE.plan",
        help="fly a QGroundControl plan: its items the path, its geoFence the fence "
        "(with --scenario's parameters and obstacles)",
    )
    start.add_argument(
        "--vehicles",
        metavar="1,2,3",
        help="vehicle ids (the sysids on one network; default: all ready)",
    )
    start.add_argument("--on-arrival", choices=("hold", "land", "rtl"), default="hold")
    start.add_argument("--wait", action="store_true", help="follow it until it ends")
    start.set_defaults(handler=_start)
    status = verbs.add_parser("status", help="one mission's state and progress")
    status.add_argument("id")
    status.add_argument("--wait", action="store_true", help="follow it until it ends")
    status.set_defaults(handler=_status)
    abort = verbs.add_parser("abort", help="brake, hold, land")
    abort.add_argument("id")
    abort.set_defaults(handler=_abort)
    listing = verbs.add_parser("list", help="the mission history, newest first")
    listing.add_argument("--limit", type=int, default=20)
    listing.set_defaults(handler=_list)
    plan = verbs.add_parser("plan", help="a mission's route as a QGroundControl .plan")
    plan.add_argument("id")
    plan.add_argument("-o", "--out", required=True, metavar="FILE.plan")
    plan.set_defaults(handler=_plan)
    logs = verbs.add_parser("log", help="download a mission's MCAP")
    logs.add_argument("id")
    logs.add_argument("-o", "--out", required=True, metavar="FILE")
    logs.set_defaults(handler=_log)


def _client(args):
    from pathlib import Path

    from api.client import ApiClient, ApiError

    token = None
    if args.token_file:
        try:
            token = Path(args.token_file).read_text().strip()
        except OSError as e:
            raise ApiError(f"cannot read the token file {args.token_file}: {e.strerror}") from e
    return ApiClient(args.api, token=token)


ENDED = ("done", "aborted", "failed", "interrupted")


def line(m: dict) -> str:
    """One status line: state, distance to goal, formation error, minimum separation."""
    p = m.get("progress") or {}

    def fmt(key: str) -> str:
        v = p.get(key)
        return "-" if v is None else f"{v:.2f} m"

    text = (
        f"{m['id']}  {m['state']:<11} to goal {fmt('distance_to_goal_m'):>9}  "
        f"formation error {fmt('formation_error_m'):>8}  "
        f"min separation {fmt('min_separation_m'):>8}"
    )
    if p.get("path_leg") is not None:
        leg = f"{p['path_leg'] + 1}/{p.get('path_legs')}"
        text += f"  leg {leg}  cross-track {fmt('cross_track_m')}"
    return text


def follow(client, mission_id: str, *, timeout_s: float = 3600.0, out=None) -> dict:
    """Poll a mission once a second (a live status line) until it ends or ``timeout_s``
    passes; returns it. The last line says why it ended (its reason), or that it was still
    going when the wait gave up: a wait always ends, and says how."""
    import sys
    import time

    out = out or sys.stderr
    deadline = time.monotonic() + timeout_s
    tty = out.isatty()
    while True:
        m = client.mission(mission_id)
        text = line(m)
        print(("\r" + text) if tty else text, end="" if tty else "\n", file=out, flush=True)
        ended = m["state"] in ENDED
        if ended or time.monotonic() > deadline:
            if tty:
                print(file=out)
            if ended and m.get("reason"):
                print(f"{mission_id}  {m['state']}: {m['reason']}", file=out, flush=True)
            elif not ended:
                print(
                    f"{mission_id}  still {m['state']} after {timeout_s:g} s: no longer followed"
                    f" (it goes on; `swarm mission abort {mission_id}` ends it)",
                    file=out,
                    flush=True,
                )
            return m
        time.sleep(1.0)


def _start(args) -> int:
    from api.client import ApiError, mission_body
    from scenarios import load_scenario

    s = load_scenario(args.scenario)
    goal = None
    given = [args.north, args.east, args.alt]
    if any(v is not None for v in given):
        if any(v is None for v in given):
            raise ApiError("give all of --north, --east and --alt (or none: the scenario's goal)")
        goal = [args.east, args.north, args.alt]
    path = None if args.path is None else parse_path(args.path)
    asked = [name for name, v in (("--north/--east/--alt", goal), ("--path", path)) if v]
    if args.plan:
        asked.append("--plan")
    if len(asked) > 1:
        raise ApiError(f"give one of {' and '.join(asked)}, not both")
    plan = None if not args.plan else read_plan_file(args.plan)
    vehicles = None
    if args.vehicles:
        try:
            vehicles = [int(x) for x in args.vehicles.split(",")]
        except ValueError:
            raise ApiError(
                f"--vehicles must be vehicle ids like 1,2,3, got {args.vehicles!r}"
            ) from None
    with _client(args) as c:
        body = mission_body(
            s, goal_enu_m=goal, vehicles=vehicles, on_arrival=args.on_arrival, path=path, plan=plan
        )
        if args.cruise is not None:
            if "path" not in body:
                raise ApiError("--cruise is a path's speed: give --path (or a path scenario)")
            body.setdefault("path_shaping", {})["cruise_mps"] = args.cruise
        m = c.start(body)
        print(m["id"])
        if args.wait:
            m = follow(c, m["id"])
            return 0 if m["state"] == "done" else 1
    return 0


def parse_path(texts: list[str]) -> list[dict]:
    """``--path`` waypoints (N,E[,ALT[,SPEED[,LOITER]]], empty fields for defaults) as the
    API's waypoint records; ApiError naming the waypoint that does not parse."""
    from api.client import ApiError

    keys = ("north_m", "east_m", "alt_m", "speed_mps", "loiter_s")
    out = []
    for k, text in enumerate(texts):
        fields = text.split(",")
        if not 2 <= len(fields) <= 5 or not all(fields[:2]):
            raise ApiError(
                f"--path waypoint {k + 1} {text!r}: give N,E[,ALT[,SPEED[,LOITER]]] in m, m/s, s"
            )
        try:
            values = {key: float(x) for key, x in zip(keys, fields, strict=False) if x != ""}
        except ValueError:
            raise ApiError(f"--path waypoint {k + 1} {text!r}: not numbers") from None
        out.append(values)
    return out


def _status(args) -> int:
    with _client(args) as c:
        if args.wait:
            m = follow(c, args.id)
            return 0 if m["state"] == "done" else 1
        print(line(c.mission(args.id)))
    return 0


def _abort(args) -> int:
    with _client(args) as c:
        print(line(c.abort(args.id)))
    return 0


def _list(args) -> int:
    with _client(args) as c:
        for m in c.missions(limit=args.limit):
            print(line(m))
    return 0


def read_plan_file(name: str) -> dict:
    """A .plan file's JSON, for the service to read (it names what it cannot fly)."""
    import json
    from pathlib import Path

    from api.client import ApiError

    try:
        plan = json.loads(Path(name).read_text(encoding="utf-8"))
    except OSError as e:
        raise ApiError(f"--plan {name}: cannot read it: {e.strerror or e}") from e
    except ValueError as e:
        raise ApiError(f"--plan {name}: not JSON: {e}") from e
    if not isinstance(plan, dict):
        raise ApiError(f"--plan {name}: a plan is a JSON object, got {type(plan).__name__}")
    return plan


def _plan(args) -> int:
    import json
    from pathlib import Path

    with _client(args) as c:
        plan = c.plan(args.id)
    out = Path(args.out)
    tmp = out.with_name(out.name + ".part")
    tmp.write_text(json.dumps(plan, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(out)
    print(out)
    return 0


def _log(args) -> int:
    with _client(args) as c:
        print(c.download_log(args.id, args.out))
    return 0
