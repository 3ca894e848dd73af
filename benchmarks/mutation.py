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
    python benchmarks/mutation.py loop --sample 24 # the event loop (minutes per mutant)
    python benchmarks/mutation.py energy --report  # print the table of a finished run
    python benchmarks/mutation.py all --json docs/results/mutation.json
    python benchmarks/mutation.py energy --sample 150   # a seeded random 150 of the mutants
    python benchmarks/mutation.py energy --recheck      # survivors against today's tests

``--sample K`` (first call only) keeps a uniform random sample of K mutants, for modules
whose full run takes many hours; the score is then an estimate, printed with its Wilson
95 % interval. ``--recheck`` applies each recorded survivor again, alone, to a copy of
this checkout and runs this checkout's test subset on it: how a stronger test is shown
to kill what the old one let pass.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module key -> (path, test subset). The subsets are the fast tests that hold each module
# against independent formulas; they run without jit compilation caches between mutants.
MODULES = {
    "rules": ("jaxnodule/_core/_rules.py", "tests/test_rule_kernels.py"),
    # the paper's forces written out (test_mechanics) and the per-link forms that the
    # assembled Hessian uses, held against the one energy (the two fast test_hessian tests)
    "energy": (
        "jaxnodule/_core/_energy.py",
        "tests/test_mechanics.py "
        "tests/test_hessian.py::test_fused_link_energy_equals_the_per_link_sums "
        "'tests/test_hessian.py::test_assembled_product_equals_the_dense_hessian[no-substrate]'",
    ),
    # the event loop: the paper's rates held against the saved frames, waiting times,
    # rest-length relaxation and noise, anchor drift, overflow flags, bit-for-bit seeds
    "loop": ("jaxnodule/_core/_loop.py", "tests/test_rules.py"),
    # implicit differentiation of the equilibrium against finite differences, solver
    # agreement, non-convergence flags, preconditioning
    "equilibrium": ("jaxnodule/_core/_equilibrium.py", "tests/test_equilibrium.py"),
    "dispersion": ("continuum/_dispersion.py", "tests/test_continuum_dispersion.py"),
    "rate": ("jaxnodule/_observables/_rate.py", "tests/test_rate_parts.py tests/test_rate.py"),
    "tracks": ("jaxnodule/_observables/_tracks.py", "tests/test_rate_parts.py tests/test_rate.py"),
    "threshold": (
        "jaxnodule/_observables/_threshold.py",
        "tests/test_threshold.py tests/test_rate.py",
    ),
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


def _sample(db: Path, k: int, seed: int) -> None:
    """Keep a uniform random sample of ``k`` of the mutants (the rest are deleted).

    For modules whose full run would take many hours: the score of a simple random sample
    is an unbiased estimate of the full score, reported with its binomial interval.
    """
    import sqlite3

    import numpy as np

    con = sqlite3.connect(db)
    done = {r[0] for r in con.execute("select job_id from work_results")}
    ids = sorted(r[0] for r in con.execute("select job_id from work_items") if r[0] not in done)
    if len(ids) <= k:
        return
    keep = set(np.random.default_rng(seed).choice(ids, size=k, replace=False).tolist())
    drop = [(i,) for i in ids if i not in keep]
    con.executemany("delete from mutation_specs where job_id = ?", drop)
    con.executemany("delete from work_items where job_id = ?", drop)
    con.commit()
    con.close()


def _prepare(
    key: str, workdir: Path, timeout: float, sample: int | None = None, report: bool = False
) -> Path:
    module, tests = MODULES[key]
    tree = workdir / key
    if not tree.exists():
        subprocess.run(["git", "clone", "-q", str(ROOT), str(tree)], check=True)
    if not report:
        # a run killed mid-mutant leaves that mutant in the file: restore it before
        # resuming (never in --report, which may run beside an exec: it would undo the
        # mutant under test and record it as a survivor)
        subprocess.run(["git", "checkout", "--", module], cwd=tree, check=True)
    (tree / "cr.toml").write_text(_config(module, tests, timeout))
    db = tree / "session.sqlite"
    if not db.exists():
        subprocess.run(["cosmic-ray", "init", "cr.toml", "session.sqlite"], cwd=tree, check=True)
        subprocess.run(["cr-filter-operators", "session.sqlite", "cr.toml"], cwd=tree, check=True)
        if sample is not None:
            _sample(db, sample, seed=0)
    return tree


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (for a sampled run's score)."""
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return (c - h, c + h)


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
        "score_95": _wilson(counts["killed"], done) if done else None,
        "survivors": sorted(survivors, key=lambda s: s["line"]),
    }


def _recheck(key: str, summary: dict) -> list[dict]:
    """Each recorded survivor applied again, alone, to a copy of *this* checkout's package
    and run against *this* checkout's test subset: killed now, or still surviving."""
    tests = [str(ROOT / t) for t in shlex.split(MODULES[key][1])]
    out = []
    for v in summary["survivors"]:
        diff = v["diff"].split("--- mutation diff ---\n", 1)[-1]
        with tempfile.TemporaryDirectory() as tmp:
            for pkg in ("jaxnodule", "continuum"):
                shutil.copytree(ROOT / pkg, Path(tmp) / pkg)
            applied = subprocess.run(
                ["patch", "-p1", "-s", "-d", tmp], input=diff, text=True, capture_output=True
            )
            if applied.returncode != 0:
                out.append({**v, "recheck": "diff does not apply"})
                continue
            # cwd = the copy: `python -m pytest` puts it first on sys.path
            run = subprocess.run(
                [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                cwd=tmp,
                capture_output=True,
                text=True,
            )
        verdict = "killed" if run.returncode != 0 else "survived"
        print(f"    line {v['line']:4d} {v['operator']:55s} {verdict}", flush=True)
        out.append({**v, "recheck": verdict})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("module", choices=[*MODULES, "all"])
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/jaxnodule-mutation"))
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    ap.add_argument("--report", action="store_true", help="only print the table")
    ap.add_argument(
        "--recheck",
        action="store_true",
        help="rerun each survivor against the current tests (implies --report)",
    )
    ap.add_argument("--json", type=Path, help="write the summaries (with survivors) here")
    ap.add_argument(
        "--sample",
        type=int,
        help="on the first call, keep a random sample of this many mutants (seed 0)",
    )
    args = ap.parse_args(argv)
    keys = list(MODULES) if args.module == "all" else [args.module]
    args.report = args.report or args.recheck
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out = []
    for key in keys:
        tree = _prepare(key, args.workdir, args.timeout, args.sample, args.report)
        if not args.report:
            subprocess.run(["cosmic-ray", "exec", "cr.toml", "session.sqlite"], cwd=tree)
        out.append(_summary(key, tree))
    print(
        f"{'module':36s} {'killed':>6s} {'surv.':>6s} {'incomp.':>7s} {'skip':>5s} "
        f"{'pend.':>5s} {'score [95 %]':>6s}"
    )
    for s in out:
        score = "-" if s["score"] is None else f"{100 * s['score']:.1f}%"
        if s["score_95"] is not None:
            score += " [{:.0f}, {:.0f}]".format(*(100 * v for v in s["score_95"]))
        print(
            f"{s['module']:36s} {s['killed']:6d} {s['survived']:6d} {s['incompetent']:7d} "
            f"{s['skipped']:5d} {s['pending']:5d} {score:>6s}"
        )
        for v in s["survivors"]:
            print(f"    survivor line {v['line']}: {v['operator']}")
    if args.recheck:
        for key, s in zip(keys, out, strict=True):
            print(f"recheck of {s['module']}'s survivors against the current tests:")
            s["survivors"] = _recheck(key, s)
            n_killed = sum(v["recheck"] == "killed" for v in s["survivors"])
            print(f"    {n_killed} of {len(s['survivors'])} now killed")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
