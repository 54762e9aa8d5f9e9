"""Mutation testing: apply each curated mutant alone to a copy of the committed tree and run the
tests that should catch it.

Usage: ``python tests/mutation/run.py [--only NAME ...] [--module MODULE ...] [--list] [--jobs N]
[--out mutation.json]`` (``make mutation``, ``make mutation MODULE=twip_codegen/sim/sensors.py``).
``--module`` runs the mutants of the named modules only (a file, ``twip_codegen/sim/sensors.py``, its
dotted name, ``twip_codegen.sim.sensors``, or a folder, ``twip_codegen/sim``), so that the run can be
checked piecewise; ``--list`` prints how many mutants each module has and runs nothing.

The mutants are in ``tests/mutation/mutants.toml``; each names a file, an exact original text
(found exactly once, or its first occurrence after the anchor ``after``), its replacement, whether
``generated/`` must be regenerated (``python -m derive`` in the copy) and the tests to run.

Each mutant gets a fresh copy of ``git archive HEAD`` (what is committed, not the working tree)
with its own ``TWIP_CACHE``, seeded with the library built for the unmutated tree (the cache is
keyed by a hash of the C sources, so a mutant of C code builds its own).  An edit under
``generated/`` also updates that file's hash in ``generated/manifest.json``, as a regeneration
would.  A mutant is *caught* when its tests fail (or ``python -m derive`` refuses it); an
original text that is not found, or a test selection that collects nothing, is an *error*.
Writes ``{"mutants": N, "caught": K, "survived": [names], "errors": [names], "modules": {file:
{"mutants", "caught", "survived", "errors", "score"}}, ...}`` and prints the score per module.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MUTANTS = Path(__file__).with_name("mutants.toml")
TIMEOUT = 600   # s per mutant; a mutant that hangs the tests counts as caught


def load_mutants() -> list[dict]:
    data = tomllib.loads(MUTANTS.read_text())
    mutants = data["mutant"]
    names = [m["name"] for m in mutants]
    if len(set(names)) != len(names):
        raise SystemExit(f"duplicate mutant names in {MUTANTS}")
    return mutants


def module_of(mutant: dict) -> str:
    """The module a mutant edits: its file, relative to the tree's root."""
    return mutant["file"]


def _module_path(spec: str) -> str:
    """A ``--module`` argument as a path: ``a.b.c`` -> ``a/b/c.py``; a path stays as it is."""
    spec = spec.strip().rstrip("/")
    if "/" not in spec and not spec.endswith((".py", ".c", ".h", ".j2", ".toml")) and "." in spec:
        dotted = spec.replace(".", "/")
        return dotted if (ROOT / dotted).is_dir() else dotted + ".py"
    return spec


def select_modules(mutants: list[dict], specs: list[str]) -> list[dict]:
    """The mutants whose file is one of ``specs`` or lies under one of them (a folder)."""
    paths = [_module_path(s) for s in specs]
    chosen = [m for m in mutants
              if any(module_of(m) == p or module_of(m).startswith(p + "/") for p in paths)]
    unknown = [s for s, p in zip(specs, paths)
               if not any(module_of(m) == p or module_of(m).startswith(p + "/") for m in mutants)]
    if unknown:
        raise SystemExit(f"no mutants in module(s): {', '.join(unknown)}")
    return chosen


def per_module(results: list[dict]) -> dict:
    """``{file: {"mutants", "caught", "survived", "errors", "score"}}``, files in sorted order."""
    out: dict[str, dict] = {}
    for r in results:
        row = out.setdefault(r["file"], {"mutants": 0, "caught": 0, "survived": [], "errors": []})
        row["mutants"] += 1
        if r["status"] == "caught":
            row["caught"] += 1
        elif r["status"] == "survived":
            row["survived"].append(r["name"])
        else:
            row["errors"].append(r["name"])
    for row in out.values():
        row["score"] = round(row["caught"] / row["mutants"], 4)
    return dict(sorted(out.items()))


def print_modules(rows: dict) -> None:
    width = max((len(f) for f in rows), default=10)
    print(f"  {'module':{width}s}  mutants  caught  score")
    for f, row in rows.items():
        extra = f"  survived {row['survived']}" if row.get("survived") else ""
        extra += f"  errors {row['errors']}" if row.get("errors") else ""
        score = f"{row['score']:6.0%}" if "score" in row else "     -"
        print(f"  {f:{width}s}  {row['mutants']:7d}  {row.get('caught', '-'):>6}  {score}{extra}")


def extract_head(dest: Path) -> None:
    """The committed tree (HEAD) into ``dest``."""
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "HEAD"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)


def env_for(tree: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env.pop("TWIP_GENERATED", None)
    env.update(PYTHONPATH=str(tree), TWIP_CACHE=str(cache), TWIP_TEST_CACHE=str(cache),
               PYTHONDONTWRITEBYTECODE="1", MPLBACKEND="Agg")
    return env


def pytest_cmd(basetemp: Path, tests: list[str]) -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
            f"--basetemp={basetemp}", *tests]


def apply(tree: Path, mutant: dict) -> str | None:
    """Edit the copy; returns an error message, or None."""
    path = tree / mutant["file"]
    if not path.is_file():
        return f"{mutant['file']} does not exist"
    text = path.read_text()
    start = 0
    if "after" in mutant:
        start = text.find(mutant["after"])
        if start < 0:
            return f"anchor {mutant['after']!r} not found in {mutant['file']}"
    original = mutant["original"]
    count = text.count(original, start)
    if count == 0 or (count > 1 and "after" not in mutant):
        return f"original text found {count} times (must be once) in {mutant['file']}: {original!r}"
    at = text.index(original, start)      # after an anchor: its first occurrence there
    path.write_text(text[:at] + mutant["replacement"] + text[at + len(original):])
    rel = Path(mutant["file"])
    if rel.parts[0] == "generated":
        manifest = tree / "generated" / "manifest.json"
        data = json.loads(manifest.read_text())
        key = rel.relative_to("generated").as_posix()
        data["files"][key] = hashlib.sha256(path.read_bytes()).hexdigest()
        manifest.write_text(json.dumps(data, indent=2) + "\n")
    return None


def run_one(base: Path, seed_cache: Path, work: Path, mutant: dict) -> dict:
    t0 = time.perf_counter()
    result = _run_one(base, seed_cache, work, mutant)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    return result


def _run_one(base: Path, seed_cache: Path, work: Path, mutant: dict) -> dict:
    tree = work / mutant["name"]
    shutil.copytree(base, tree, symlinks=True)
    cache = tree / ".twip-cache"
    shutil.copytree(seed_cache, cache)
    out = {"name": mutant["name"], "file": mutant["file"], "tests": mutant["tests"]}
    try:
        error = apply(tree, mutant)
        if error:
            return {**out, "status": "error", "detail": error}
        env = env_for(tree, cache)
        if mutant.get("regenerate", False):
            gen = subprocess.run([sys.executable, "-m", "derive"], cwd=tree, env=env,
                                 capture_output=True, text=True, timeout=TIMEOUT)
            if gen.returncode != 0:
                last = (gen.stderr.strip().splitlines() or ["?"])[-1]
                return {**out, "status": "caught", "detail": f"python -m derive refused it: {last}"}
        try:
            proc = subprocess.run(pytest_cmd(tree / ".pytest-tmp", mutant["tests"]), cwd=tree, env=env,
                                  capture_output=True, text=True, timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            return {**out, "status": "caught", "detail": f"tests timed out after {TIMEOUT} s"}
        tail = (proc.stdout.strip().splitlines() or [""])[-1]
        if proc.returncode == 0:
            return {**out, "status": "survived", "detail": tail}
        if proc.returncode in (1, 2) and ("failed" in tail or "error" in tail):
            failed = [ln.split(" ")[1] for ln in proc.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
            return {**out, "status": "caught", "detail": tail, "failed": failed[:3]}
        return {**out, "status": "error", "detail": f"pytest exit {proc.returncode}: {tail}"}
    finally:
        shutil.rmtree(tree, ignore_errors=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="run only these mutants")
    parser.add_argument("--module", nargs="*", help="run only the mutants of these modules (file, dotted name "
                        "or folder)")
    parser.add_argument("--list", action="store_true", help="print the mutants per module and run nothing")
    parser.add_argument("--jobs", type=int, default=2, help="mutants run at once (default 2)")
    parser.add_argument("--out", default=str(ROOT / "mutation.json"))
    args = parser.parse_args(argv)
    mutants = load_mutants()
    if args.only:
        unknown = set(args.only) - {m["name"] for m in mutants}
        if unknown:
            raise SystemExit(f"unknown mutants: {', '.join(sorted(unknown))}")
        mutants = [m for m in mutants if m["name"] in args.only]
    if args.module:
        mutants = select_modules(mutants, args.module)
    if args.list:
        counts: dict[str, dict] = {}
        for m in mutants:
            counts.setdefault(module_of(m), {"mutants": 0})["mutants"] += 1
        print_modules(dict(sorted(counts.items())))
        print(f"{len(mutants)} mutants in {len(counts)} modules")
        return 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="twip-mutation-") as tmp:
        work = Path(tmp)
        base = work / "base"
        extract_head(base)
        seed_cache = work / "seed-cache"
        subprocess.run([sys.executable, "-c", "from twip_codegen.model.native import library; library()"],
                       cwd=base, env=env_for(base, seed_cache), check=True)
        # The unmutated tree must pass every selected test (else every mutant looks caught); it
        # runs alongside the mutants, and a failure voids the score.
        tests = sorted({t for m in mutants for t in m["tests"]})
        whole = {t for t in tests if "::" not in t}
        tests = [t for t in tests if t in whole or t.split("::")[0] not in whole]
        print(f"baseline: {len(tests)} test selections on the unmutated tree, alongside "
              f"{len(mutants)} mutants, {args.jobs} at a time", flush=True)
        base_log = work / "baseline.log"
        with open(base_log, "w") as log:
            baseline = subprocess.Popen(pytest_cmd(work / "base-tmp", tests), cwd=base,
                                        env=env_for(base, seed_cache), stdout=log, stderr=subprocess.STDOUT)
        results = []
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            futures = [pool.submit(run_one, base, seed_cache, work, m) for m in mutants]
            for future in as_completed(futures):
                r = future.result()
                results.append(r)
                print(f"  {r['status']:8s} {r['name']:40s} {r['seconds']:6.1f} s  {r.get('detail', '')[:90]}",
                      flush=True)
        if baseline.wait() != 0:
            print(base_log.read_text()[-4000:])
            raise SystemExit("the unmutated tree fails its tests: no mutation score")
        print("baseline passed", flush=True)
    order = {m["name"]: k for k, m in enumerate(mutants)}
    results.sort(key=lambda r: order[r["name"]])
    caught = [r["name"] for r in results if r["status"] == "caught"]
    survived = [r["name"] for r in results if r["status"] == "survived"]
    errors = [r["name"] for r in results if r["status"] == "error"]
    elapsed = time.perf_counter() - t0
    summary = {"mutants": len(results), "caught": len(caught), "survived": survived, "errors": errors,
               "score": round(len(caught) / len(results), 4) if results else None,
               "seconds": round(elapsed, 1), "modules": per_module(results), "results": results}
    Path(args.out).write_text(json.dumps(summary, indent=2) + "\n")
    print_modules(summary["modules"])
    print(f"mutation: {len(caught)} of {len(results)} mutants caught ({summary['score']:.1%}), "
          f"{len(survived)} survived {survived}, {len(errors)} errors {errors}, in {elapsed:.0f} s; "
          f"written to {args.out}")
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
