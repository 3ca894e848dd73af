"""Mutation testing of the core modules with cosmic-ray (issue 19; not part of CI).

Each mutant is one small edit of a core module (an arithmetic operator swapped, a number
changed, a comparison flipped, a unary minus dropped, ...). A mutant is *killed* when the
module's test subset fails on it, *survives* when the subset passes. The score is
killed / (killed + survived); every survivor is either killed by a new or stronger test or
written down in docs/testing.md as equivalent (the mutation does not change behaviour).

cosmic-ray mutates the files of its working tree in place, so each module runs in its own
clone of this checkout under ``--workdir`` (made on the first call; delete it to test
newer tests); the session database there is kept, and a second call resumes the pending
mutants instead of starting again.

Operators left out (recorded as skipped, not counted): replacements of an arithmetic
operator (+ − × / **) by a bitwise, shift, floor-division or modulo operator. On the
float expressions of these modules they raise a ``TypeError`` at trace time, so every one
is killed by any test that calls the function; counting them would only inflate the score.
Replacements among & | ^ on boolean masks are kept.

Usage (``pip install cosmic-ray``; nice it on a shared machine)::

    python benchmarks/mutation.py rules            # jaxnodule/_core/_rules.py
    python benchmarks/mutation.py energy --report  # print the table of a finished run
    python benchmarks/mutation.py all --json docs/results/mutation.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module key -> (path, test subset). The subsets are the fast tests that hold each module
# against independent formulas; they run without jit compilation caches between mutants.
MODULES = {
    "rules": ("jaxnodule/_core/_rules.py", "tests/test_rule_kernels.py"),
    "energy": ("jaxnodule/_core/_energy.py", "tests/test_mechanics.py"),
    "dispersion": ("continuum/_dispersion.py", "tests/test_continuum_dispersion.py"),
    "rate": ("jaxnodule/_observables/_rate.py", "tests/test_rate.py"),
}

ARITH = "(Add|Sub|Mul|Div|Pow)"
EXCLUDE = [f"core/ReplaceBinaryOperator_{ARITH}_(BitOr|BitAnd|BitXor|LShift|RShift|FloorDiv|Mod)"]


def _config(module: str, tests: str, timeout: float) -> str:
    return (
        "[cosmic-ray]\n"
        f'module-path = "{module}"\n'
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f'test-command = "{sys.executable} -m pytest -x -q -p no:cacheprovider '
        f'-p no:randomly {tests}"\n\n'
        '[cosmic-ray.distributor]\nname = "local"\n\n'
        "[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = {json.dumps(EXCLUDE)}\n"
    )


def _prepare(key: str, workdir: Path, timeout: float) -> Path:
    module, tests = MODULES[key]
    tree = workdir / key
    if not tree.exists():
        subprocess.run(["git", "clone", "-q", str(ROOT), str(tree)], check=True)
    # a run killed mid-mutant leaves that mutant in the file: restore it before resuming
    subprocess.run(["git", "checkout", "--", module], cwd=tree, check=True)
    (tree / "cr.toml").write_text(_config(module, tests, timeout))
    db = tree / "session.sqlite"
    if not db.exists():
        subprocess.run(["cosmic-ray", "init", "cr.toml", "session.sqlite"], cwd=tree, check=True)
        subprocess.run(["cr-filter-operators", "session.sqlite", "cr.toml"], cwd=tree, check=True)
    return tree


def _summary(key: str, tree: Path) -> dict:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    counts = {"killed": 0, "survived": 0, "incompetent": 0, "skipped": 0, "pending": 0}
    survivors = []
    with use_db(str(tree / "session.sqlite"), WorkDB.Mode.open) as db:
        counts["pending"] = sum(1 for _ in db.pending_work_items)
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                counts["skipped"] += 1
            elif result.test_outcome == TestOutcome.KILLED:
                counts["killed"] += 1
            elif result.test_outcome == TestOutcome.INCOMPETENT:
                counts["incompetent"] += 1
            else:
                counts["survived"] += 1
                m = item.mutations[0]
                survivors.append(
                    {
                        "line": m.start_pos[0],
                        "operator": m.operator_name,
                        "occurrence": m.occurrence,
                        "diff": result.diff,
                    }
                )
    done = counts["killed"] + counts["survived"]
    return {
        "module": MODULES[key][0],
        "tests": MODULES[key][1],
        **counts,
        "score": counts["killed"] / done if done else None,
        "survivors": sorted(survivors, key=lambda s: s["line"]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("module", choices=[*MODULES, "all"])
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/jaxnodule-mutation"))
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    ap.add_argument("--report", action="store_true", help="only print the table")
    ap.add_argument("--json", type=Path, help="write the summaries (with survivors) here")
    args = ap.parse_args(argv)
    keys = list(MODULES) if args.module == "all" else [args.module]
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out = []
    for key in keys:
        tree = _prepare(key, args.workdir, args.timeout)
        if not args.report:
            subprocess.run(["cosmic-ray", "exec", "cr.toml", "session.sqlite"], cwd=tree)
        out.append(_summary(key, tree))
    print(
        f"{'module':36s} {'killed':>6s} {'surv.':>6s} {'incomp.':>7s} {'skip':>5s} "
        f"{'pend.':>5s} {'score':>6s}"
    )
    for s in out:
        score = "-" if s["score"] is None else f"{100 * s['score']:.1f}%"
        print(
            f"{s['module']:36s} {s['killed']:6d} {s['survived']:6d} {s['incompetent']:7d} "
            f"{s['skipped']:5d} {s['pending']:5d} {score:>6s}"
        )
        for v in s["survivors"]:
            print(f"    survivor line {v['line']}: {v['operator']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
