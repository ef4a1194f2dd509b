"""The help texts of ``qpbench`` and ``qpbench run``: what a new user reads first."""

DESCRIPTION = """\
qpbench: a QP-solver benchmark for model predictive control. It flies the paper
"Learning Model Predictive Control for Drone Racing" (an LQR lap, an MPC lap and 30 LMPC
laps learnt from the LQR lap) with each QP solver you name, judges every answer by the
same rule, and writes results.json, solves.csv, laps.npz and report.md (which solver to
pick, and why) into --out.

'qpbench [run] [options]' runs the experiment (run is the default subcommand); its
options are listed by 'qpbench run --help'."""
"""The head of ``qpbench --help``."""
EPILOG = """\
examples:
  qpbench --solvers piqp,osqp --constraints paper
      the paper's experiment as its authors posed it (their quadratic slacks), PIQP and
      OSQP side by side: LQR lap, MPC lap, 30 LMPC laps
  qpbench --solvers piqp,osqp
      the same laps in the safe form (the default: an exact tube with a 0.5 m margin)
  qpbench --solvers all --laps 5
      every installed solver, safe form, five LMPC laps
  qpbench list
      which solvers are installed, their versions and modes
  qpbench compare BASE_DIR NEW_DIR
      CI: per-case ratios of two runs, exit 1 on a regression
  qpbench report qpbench-results
      re-render report.md and its figures from a run's files

exit codes: 0 success; 1 a comparison found a regression; 2 bad usage or bad input (one
line on stderr); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM). An interrupted run
goes on with 'qpbench run --resume DIR'."""
"""The tail of ``qpbench --help``."""
RUN_DESCRIPTION = """\
Fly the paper's experiment with each named solver: the LQR lap (no QP), the MPC lap and
the LMPC laps (LMPC starts from the LQR lap as its first safe set). Each combination of
controller, solver, mode, profile and constraint form is one case, run in its own worker
process; each case's line is printed as it ends, and the run then replays the MPC lap's
and the first LMPC lap's QPs across the solvers (open loop) and writes report.md.

modes: cold (a fresh setup each step), warm (a fresh setup with the previous plan as a
  hint), hot (one workspace updated in place each step); a solver runs the modes it can.
profiles: default (the solver's own settings), low, mid, high (its absolute tolerances at
  1e-3, 1e-6, 1e-9, relative ones at 0). Every answer is judged by the same rule: each row
  within the profile's tolerance of its own size (1e-3 for default), each variable's
  stationarity within it, and at most one step (0.05 s) of lap time above the optimum.
constraint forms: paper (the authors' QP: quadratic slacks, the tube in the paper's cost
  units), safe (an exact form: a 0.5 m margin inside the tube, an exact L1 tube penalty,
  a Huber terminal slack, costs in steps of lap time). docs/constraints.md."""
"""The head of ``qpbench run --help``."""
RUN_EPILOG = """\
examples:
  qpbench run --solvers piqp,osqp --constraints paper,safe
      both constraint forms with PIQP and OSQP: the paper's QP and the exact one
  qpbench run --solvers osqp --profiles default,high --modes hot,cold --laps 10
      OSQP at its own and at 1e-9 tolerances, hot and cold, 10 LMPC laps (safe form)
  qpbench run --solvers clarabel --track loop --controllers lqr,mpc --no-replay
      the LQR and MPC laps of the bundled loop track with Clarabel, no open-loop replay
  qpbench run --resume qpbench-results
      finish an interrupted run with its own options, keeping its finished cases"""
"""The tail of ``qpbench run --help``."""
