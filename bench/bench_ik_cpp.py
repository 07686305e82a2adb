"""Benchmark: the 30 s stairway CLIK at 1 kHz (J^-1 on x, y, z, phi, K = 50, the shipped
start offset), the workbench loop (one CasADi ``mapaccum``, interpreted and compiled as C)
against the same loop written in C++ over pinocchio (``bench/clik_pinocchio.cpp``, built
here with the pinocchio headers the pin wheel ships and Eigen's from cmeel-eigen).

Run from the repository root (needs g++ and ``pip install cmeel-eigen`` for Eigen's headers)::

    python bench/bench_ik_cpp.py [--repeats 5]

Without the headers or a C++ compiler it says so and times the workbench loops only.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sysconfig
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from workbench import robots
from workbench.compiled import compiled
from workbench.ocp.ik import FirstOrder, Inverse, Scheme, closed_form_step, solve_clik
from workbench.problem import read_problem_file
from workbench.robots.scara import URDF_PATH, motorless_pi
from workbench.stages.plan import PlanStage
from workbench.tasks import TaskSpace

HERE = Path(__file__).resolve().parent
PREFIX = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix"
DEFINES = (  # pinocchio's INTERFACE_COMPILE_DEFINITIONS (lib/cmake/pinocchio)
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
    "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
)


def build_cpp(folder: Path) -> Path | None:
    """The C++ loop built with g++ -O2, or None (with the reason printed)."""
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        print("no C++ compiler: the C++ loop is not timed")
        return None
    if not (PREFIX / "include" / "pinocchio").is_dir() or not (PREFIX / "include" / "eigen3" / "Eigen").is_dir():
        print(f"no pinocchio or Eigen headers under {PREFIX} (pip install cmeel-eigen): the C++ loop is not timed")
        return None
    exe = folder / "clik_pinocchio"
    cmd = [
        cxx,
        "-O2",
        "-std=c++17",
        "-DNDEBUG",
        *DEFINES,
        f"-I{PREFIX / 'include'}",
        f"-I{PREFIX / 'include' / 'eigen3'}",
    ]
    cmd += [str(HERE / "clik_pinocchio.cpp"), "-o", str(exe), f"-L{PREFIX / 'lib'}", "-lpinocchio_default"]
    cmd += ["-lboost_serialization", f"-Wl,-rpath,{PREFIX / 'lib'}"]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        print("the C++ loop does not build:", (done.stderr.strip().splitlines() or ["?"])[0])
        return None
    print(f"built the C++ loop in {time.perf_counter() - t0:.0f} s")
    return exe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    scara = robots.load("scara")
    robot = scara.with_pi(motorless_pi(scara.pi))  # kinematics only: the URDF's links
    problem = read_problem_file(HERE.parent / "workbench" / "problems" / "stairway.toml")
    spec = PlanStage().read(problem.tables["plan"], robot, problem)
    task = spec.path.sample(1000.0)
    N, dt, K = task.t.size, 1e-3, 50.0
    q0 = robot.analytic_ik.point(task.p[0], task.phi[0], 1) + np.array([0.05, -0.05, 0.02, 0.1])
    scheme = Scheme(TaskSpace(("x", "y", "z", "phi")), FirstOrder(K=K), Inverse())
    U = task.reference()

    # workbench: solve_clik (interpreted mapaccum), and the same mapaccum compiled as C
    def best(fn) -> float:
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return min(times)

    ref = solve_clik(robot, task, scheme, q0)
    t_wb = best(lambda: solve_clik(robot, task, scheme, q0))
    loop = closed_form_step(robot, scheme, dt).mapaccum(N)
    t0 = time.perf_counter()
    fast = compiled(loop)
    build_s = time.perf_counter() - t0
    x0 = ca.DM(np.concatenate([q0, np.zeros(4)]))
    U_T = ca.DM(U.T)
    X = np.array(fast(x0, U_T)[0])
    gap = np.abs(X[:4, :-1].T - ref.joints.q[1:]).max()  # X[:, k]: the state after step k
    print(f"compiled loop against solve_clik: max |q difference| {gap:.1e}")
    t_cp = best(lambda: fast(x0, U_T))
    q_wb = X[:4, -1]

    solve_clik(robot, task, scheme, q0, compiled=True)  # compiles its chunk's loop once (cached)
    t_sc = best(lambda: solve_clik(robot, task, scheme, q0, compiled=True))
    results = {
        "workbench solve_clik (interpreted mapaccum)": t_wb,
        "workbench solve_clik(compiled=True)": t_sc,
        "workbench mapaccum of all steps compiled": t_cp,
    }
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        exe = build_cpp(folder)
        if exe is not None:
            pin.buildModelFromUrdf(str(URDF_PATH)).saveToBinary(str(folder / "model.bin"))
            rows = np.column_stack([task.p, task.dp, task.phi, task.dphi])
            np.concatenate([np.pad(q0, (0, 4))[None], rows]).astype(np.float64).tofile(folder / "reference.bin")
            out = subprocess.run(
                [str(exe), str(folder / "model.bin"), str(folder / "reference.bin"), "link4", str(K), str(dt), str(args.repeats)],
                capture_output=True, text=True, check=True,
            ).stdout.split()  # fmt: skip
            results["C++ over pinocchio"] = float(out[0])
            q_cpp = np.array([float(v) for v in out[1:]])
            print(
                f"final q, C++ against the compiled workbench loop: max |difference| {np.abs(q_cpp - q_wb).max():.1e}"
            )
    print(f"stairway CLIK, {N:,} steps at 1 kHz, best of {args.repeats} (compiling the loop: {build_s:.1f} s)")
    base = results.get("C++ over pinocchio")
    for name, s in results.items():
        ratio = f"  {s / base:.2f}x the C++ loop" if base else ""
        print(f"  {name:<45} {s * 1e3:8.1f} ms  {s / N * 1e6:6.2f} us a step{ratio}")


if __name__ == "__main__":
    main()
