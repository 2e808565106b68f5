#!/usr/bin/env python3
"""measure -> design -> simulate -> download through the fdtune REST API (docs/API.md), with the
Python standard library only.

Usage: scripts/examples/run_api.py [BASE_URL] [OUT_DIR]
  BASE_URL  default http://127.0.0.1:8080 (a running `fdtune serve`)
  OUT_DIR   default ./fdtune-api-run (the downloads)
FDTUNE_TOKEN: the access token, if the server needs one.
"""
import json
import os
import pathlib
import sys
import time
import urllib.error
import urllib.request

BASE = (sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8080").rstrip("/")
OUT = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else "fdtune-api-run")
API = BASE + "/api/v1"
SPEC_FILE = pathlib.Path(__file__).resolve().parent.parent.parent / "models" / "examples" / "arm_design_spec_robust.json"


def request(method, path, body=None, raw=False):
    """One request; the decoded JSON answer (or the bytes with raw=True). Exits on an HTTP error
    with the problem document's detail and field."""
    headers = {"Content-Type": "application/json"}
    if os.environ.get("FDTUNE_TOKEN"):
        headers["Authorization"] = "Bearer " + os.environ["FDTUNE_TOKEN"]
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(API + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=60) as response:
            payload = response.read()
    except urllib.error.HTTPError as error:
        problem = error.read().decode(errors="replace")
        try:
            p = json.loads(problem)
            problem = p.get("detail", problem) + (" (field " + p["field"] + ")" if p.get("field") else "")
        except ValueError:
            pass
        sys.exit(f"{method} {path}: HTTP {error.code}: {problem}")
    except urllib.error.URLError as error:
        sys.exit(f"{method} {path}: no answer from {BASE} ({error.reason}); is `fdtune serve` running?")
    return payload if raw else json.loads(payload)


def wait(job):
    """Polls a job until it has finished, printing its progress; returns its result."""
    while True:
        job = request("GET", "/jobs/" + job["id"])
        print(f"\r  {job['state']:9s} {job['progress'] * 100:3.0f}%  {job['stage'][:60]:60s}", end="", file=sys.stderr)
        if job["finished"] is not None:
            break
        time.sleep(0.5)
    print(file=sys.stderr)
    if job["state"] != "succeeded":
        sys.exit(f"job {job['id']} {job['state']}: {job['error']}")
    return job["result"]


def main():
    OUT.mkdir(parents=True, exist_ok=True)

    print("measure: two points on the simulated cylindrical arm", file=sys.stderr)
    measured = wait(request("POST", "/jobs", {
        "kind": "measure", "name": "example: two points", "model": "cylindrical", "compensation": False,
        "grid": [{"name": "near", "r_m": 0.30, "h_m": 0.3}, {"name": "far", "r_m": 0.45, "h_m": 0.3}]}))
    frf = measured["frf"]
    print("  FRF set", frf, file=sys.stderr)

    print("design: the robust arm spec on the measured set", file=sys.stderr)
    spec = json.loads(SPEC_FILE.read_text())
    spec["frf"] = {"id": frf}
    request("PUT", "/specs/example-spec", spec)
    design = wait(request("POST", "/jobs", {"kind": "design", "name": "example design", "spec": "example-spec"}))["design"]
    print("  design", design + ":", request("GET", "/designs/" + design)["status"], file=sys.stderr)

    print("simulate: the design along the Hilbert curve", file=sys.stderr)
    run = wait(request("POST", "/jobs", {"kind": "simulate", "design": design, "hilbert_order": 1, "compensation": False}))["run"]
    print("  run", run, file=sys.stderr)

    print(f"download to {OUT}/", file=sys.stderr)
    downloads = {
        "frf.json": f"/frfs/{frf}", "frf.csv": f"/frfs/{frf}?format=csv", "frf.mat": f"/frfs/{frf}?format=mat",
        "design.json": f"/designs/{design}", "fdtune_controller.h": f"/designs/{design}/header",
        "run.json": f"/runs/{run}", "trace.json": f"/runs/{run}/trace?max_points=1000",
    }
    for name, path in downloads.items():
        data = request("GET", path, raw=True)
        (OUT / name).write_bytes(data)
        print(f"  {name:22s} {len(data):9d} bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
