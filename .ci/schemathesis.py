#!/usr/bin/env python3
"""Fuzzes a live strider-server from its own OpenAPI document with schemathesis, once with a
commander token and once with an agent token, and fails on any 5xx, any answer the document
does not list (status, content type, body schema, headers), any schema-invalid request that
is accepted, any route that answers without its token, a crash, or a run too small: fewer
than --min-cases cases for a role, or an operation no case reached.

The server binds 127.0.0.1 on a free port, with its database in a temporary folder. Before
the runs it is given a session of the agent's responder `fuzz` with strides, a building on
the earth, a plan on floor 0 and an entrance, and schemathesis is told those names (for
half of its cases), so that cases reach the handlers' logic and not only their 404s.

Usage: .ci/schemathesis.py --server target/debug/strider-server --st PATH/TO/st
"""

import argparse
import json
import os
import secrets
import select
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

CHECKS = ",".join(
    [
        "not_a_server_error",
        "status_code_conformance",
        "content_type_conformance",
        "response_schema_conformance",
        "response_headers_conformance",
        "negative_data_rejection",
        "ignored_auth",
        "unsupported_method",
        "allow_header_conformance",
        "missing_required_header",
    ]
)

RESPONDER = "fuzz"

# Longest both runs may take together (s): they take about 10 minutes on 2 cores.
RUN_LIMIT_S = 40 * 60

CONFIG = """
[dictionaries.names]
values = ["fuzz"]

[dictionaries.ids]
values = [{session}]

[dictionaries.floors]
values = [0]

[parameters]
"path.name" = {{ dictionary = "names", probability = 0.5 }}
"path.id" = {{ dictionary = "ids", probability = 0.5 }}
"path.floor" = {{ dictionary = "floors", probability = 0.5 }}
"query.responder" = {{ dictionary = "names", probability = 0.5 }}
"body.responder" = {{ dictionary = "names", probability = 0.5 }}
"""

PLAN = (
    b'<svg xmlns="http://www.w3.org/2000/svg" width="200" height="100">'
    b'<rect width="200" height="100" fill="#eee"/></svg>'
)


def call(base, token, method, path, body=None, content_type="application/json"):
    data = None
    if body is not None:
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
    request = urllib.request.Request(base + path, data=data, method=method)
    request.add_header("Authorization", f"Bearer {token}")
    if data is not None:
        request.add_header("Content-Type", content_type)
    with urllib.request.urlopen(request, timeout=10) as answer:
        return json.loads(answer.read() or b"null")


def seed(base, commander, agent):
    """What the cases can find: a session with strides, a building, a plan, an entrance.
    Strides 1 to 20 end at 23.1 s: the document's example batch (seq 21, from 23.1 s) is
    the next stride, so the examples phase stores one."""
    session = call(
        base,
        agent,
        "POST",
        "/api/v1/sessions",
        {
            "responder": RESPONDER,
            "agent_started_ms": int(time.time() * 1000),
            "north": "true",
            "client_session": "schemathesis",
        },
    )["session_id"]
    strides = [
        {
            "seq": k,
            "agent_time_ms": int(time.time() * 1000),
            "t_start_s": 1.1 * k,
            "t_depart_s": 1.1 * k + 0.4,
            "t_end_s": 1.1 * (k + 1),
            "dn_m": 1.2,
            "de_m": 0.1,
            "du_m": -0.0,
            "heading_rad": 0.08,
            "heading_source": "magnetometer",
            "flags": 0,
            "gait": "walk",
        }
        for k in range(1, 21)
    ]
    call(base, agent, "POST", f"/api/v1/sessions/{session}/strides", {"strides": strides})
    call(
        base,
        commander,
        "PUT",
        "/api/v1/building",
        {"storey_height_m": 3.0, "geo": {"lat": 52.0, "lon": 4.3, "rotation_deg": 10.0}},
    )
    call(base, commander, "PUT", "/api/v1/building/plans/0?name=ground", PLAN, "image/svg+xml")
    call(
        base,
        commander,
        "POST",
        "/api/v1/building/entrances",
        {"name": "door", "floor": 0, "north_m": 0.0, "east_m": 0.0},
    )
    return session


def start(server, folder, tokens):
    log = open(folder / "server.log", "wb")
    proc = subprocess.Popen(
        [
            server,
            "--listen",
            "127.0.0.1:0",
            "--db",
            str(folder / "strider.db"),
            "--bootstrap-tokens",
            tokens,
        ],
        stdout=subprocess.PIPE,
        stderr=log,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    # the server prints one line once it listens; 60 s is far more than it takes
    ready = select.select([proc.stdout], [], [], 60)[0]
    line = proc.stdout.readline().decode() if ready else ""
    if not line.startswith("listening on "):
        proc.kill()
        sys.exit(f"the server did not start: {line!r}; see {folder / 'server.log'}")
    return proc, line.split()[-1]


COLUMNS = ["2xx", "304", "400", "401", "403", "404", "409", "413", "415", "422", "other"]


def column(status):
    if 200 <= status < 300:
        return "2xx"
    return str(status) if str(status) in COLUMNS else "other"


def tally(events_path):
    """Cases per operation and their answers, from the run's events. Stateful scenarios
    (chains of calls) are counted apart, by the operation of each call's label when the
    scenario has one."""
    per_op = {}
    for line in open(events_path, encoding="utf-8"):
        event = json.loads(line).get("ScenarioFinished")
        if not event:
            continue
        recorder = event["recorder"]
        label = recorder["label"]
        row = per_op.setdefault(label, {"cases": 0, **{c: 0 for c in COLUMNS}})
        row["cases"] += len(recorder.get("cases", {}))
        for interaction in recorder.get("interactions", {}).values():
            response = interaction.get("response")
            row[column(response["status_code"]) if response else "other"] += 1
    return per_op


def summary(report, per_op, operations, role):
    """The run's figures, and what is wrong with it (empty: nothing)."""
    problems = []
    cases = report["test_cases"]["generated"]
    print(f"\n== {role}: {cases} cases, stop reason {report['stop_reason']}")
    print(f"{'operation':50} {'cases':>6} " + " ".join(f"{c:>5}" for c in COLUMNS))
    for op in sorted(per_op):
        row = per_op[op]
        print(f"{op[:50]:50} {row['cases']:6} " + " ".join(f"{row[c]:5}" for c in COLUMNS))
    if report["failures"]:
        problems.append(f"{len(report['failures'])} failures: {report['failures']}")
    if report["errors"]:
        problems.append(f"errors: {report['errors']}")
    ops = report["operations"]
    if ops["tested"] != ops["total"] or ops["errored"]:
        problems.append(f"operations: {ops}")
    # schemathesis leaves out the document it was given; this script reads it itself
    unreached = [
        op
        for op in operations
        if op != "GET /api/v1/openapi.json" and per_op.get(op, {}).get("cases", 0) == 0
    ]
    if unreached:
        problems.append(f"operations no case reached: {unreached}")
    return cases, problems


def operations_of(base):
    with urllib.request.urlopen(base + "/api/v1/openapi.json", timeout=10) as answer:
        doc = json.loads(answer.read())
    return sorted(
        f"{method.upper()} {path}" for path, item in doc["paths"].items() for method in item
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", required=True, help="the strider-server binary")
    parser.add_argument("--st", required=True, help="schemathesis' `st` command")
    parser.add_argument("--min-cases", type=int, default=20_000, help="per role")
    parser.add_argument("--max-examples", type=int, default=1100, help="per operation and phase")
    parser.add_argument("--seed", type=int, default=int(os.environ.get("STRIDER_FUZZ_SEED", "18")))
    parser.add_argument("--report-dir", type=Path, help="keep the reports here")
    args = parser.parse_args()
    args.st = str(Path(args.st).resolve())
    args.server = str(Path(args.server).resolve())

    commander, agent = secrets.token_hex(16), secrets.token_hex(16)
    failed = []
    with tempfile.TemporaryDirectory(prefix="strider-fuzz-") as tmp:
        folder = Path(tmp)
        reports = args.report_dir or folder
        reports.mkdir(parents=True, exist_ok=True)
        proc, base = start(args.server, folder, f"commander:{commander},agent:{RESPONDER}:{agent}")
        runs = {}
        try:
            session = seed(base, commander, agent)
            config = folder / "schemathesis.toml"
            config.write_text(CONFIG.format(session=session))
            operations = operations_of(base)
            # the two roles at once, one core each: schemathesis' generation is the cost
            for role, token in (("commander", commander), ("agent", agent)):
                paths = (reports / f"schemathesis-{role}.json", reports / f"schemathesis-{role}.ndjson")
                command = [
                    args.st,
                    "--config-file",
                    str(config),
                    "run",
                    f"{base}/api/v1/openapi.json",
                    "-H",
                    f"Authorization: Bearer {token}",
                    "--checks",
                    CHECKS,
                    "--max-examples",
                    str(args.max_examples),
                    "--seed",
                    str(args.seed),
                    "--request-timeout",
                    "30",
                    "--report",
                    "json,ndjson",
                    "--report-json-path",
                    str(paths[0]),
                    "--report-ndjson-path",
                    str(paths[1]),
                ]
                output = open(folder / f"schemathesis-{role}.log", "w+b")
                # in the temporary folder: schemathesis keeps a cache where it runs
                run = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT, cwd=folder)
                runs[role] = (run, output, paths)
            started = time.monotonic()
            for role, (run, output, (report_path, events_path)) in runs.items():
                try:
                    code = run.wait(timeout=max(1, RUN_LIMIT_S - (time.monotonic() - started)))
                except subprocess.TimeoutExpired:
                    run.kill()
                    code = run.wait()
                    failed.append(f"{role}: schemathesis took longer than {RUN_LIMIT_S} s")
                output.seek(0)
                text = output.read().decode(errors="replace")
                if not report_path.exists():
                    print(text)
                    failed.append(f"{role}: schemathesis exited {code} with no report")
                    continue
                report = json.loads(report_path.read_text())
                cases, problems = summary(report, tally(events_path), operations, role)
                print(f"   {report['running_time']:.0f} s, schemathesis exit {code}")
                if cases < args.min_cases:
                    problems.append(f"{cases} cases, fewer than {args.min_cases}")
                if code != 0 and not problems:
                    problems.append(f"schemathesis exited {code}")
                if problems:
                    print(text)
                    failed += [f"{role}: {p}" for p in problems]
            print(f"\nboth roles in {time.monotonic() - started:.0f} s")
            if proc.poll() is not None:
                failed.append(f"the server exited ({proc.returncode}) during the runs")
        finally:
            # schemathesis first (an exception above must not leave it running against a
            # folder about to be deleted), then the server
            for run, _, _ in runs.values():
                if run.poll() is None:
                    run.kill()
                    run.wait()
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    code = proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    code = "killed after 30 s"
                if code != 0:
                    failed.append(f"the server's stop ended with {code}")
        log = (folder / "server.log").read_text(errors="replace")
        if "panicked" in log:
            failed.append("the server's log shows a panic:\n" + log[-4000:])
    if failed:
        print("\nFAILED:\n" + "\n".join(failed))
        sys.exit(1)
    print("\nschemathesis: no failure")


if __name__ == "__main__":
    main()
