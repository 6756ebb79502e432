"""
Convergence on a sound wave
===========================

Convergence of SPH on a linear sound wave: the error falls as the square of the spacing.

A right-moving sound wave of relative amplitude 1e-6 (one wavelength in the periodic box
[0, 1], sound speed 1) runs once around the box; the exact solution is the initial wave
(:class:`spheral.analytic.AcousticWave`). The built-in ``acoustic`` scene follows Spheral's
AcousticWave-1d.py test (integrated density and H, compatible energy, Verlet, Courant
0.35) with a quintic B-spline at 2 nodes per h. This script runs it at doubling
resolutions and fits the observed order of the L1 density error.

What to expect: L1 errors of order 1e-7 at n = 32 falling by about 3.5x per doubling,
observed orders of about 1.8 to 1.9, approaching 2 (a second-order method on a smooth problem); the
four runs take a few seconds together.

Run: ``python examples/acoustic_convergence.py [n0 [levels]]``
Writes acoustic_convergence.png (error against n, with a slope-2 guide).
"""

import sys

import matplotlib

matplotlib.use("Agg")  # write files, no window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from spheral.controller import Controller  # noqa: E402
from spheral.scenes.acoustic import Acoustic  # noqa: E402

n0 = int(sys.argv[1]) if len(sys.argv) > 1 else 32
levels = int(sys.argv[2]) if len(sys.argv) > 2 else 4
resolutions = [n0 * 2 ** k for k in range(levels)]

errors = []
for n in resolutions:
    problem = Acoustic(n=n).build()
    controller = Controller(problem.integrator, progress=False, print_stats=False)
    controller.advance(problem.goal_time)
    err = problem.errors(problem.db, controller.time)["mass density"]["L1"]
    errors.append(err)
    order = "" if len(errors) == 1 else f"   observed order {np.log2(errors[-2] / err):.2f}"
    print(f"n = {n:5d}: {controller.cycle:4d} steps, L1(rho) = {err:.3e}{order}")

slope, _ = np.polyfit(np.log(resolutions), np.log(errors), 1)
print(f"least-squares order over all resolutions: {-slope:.2f}")

fig, ax = plt.subplots(figsize=(4.5, 3.5), layout="constrained")
ax.loglog(resolutions, errors, "o-", label="spheral")
guide = errors[0] * (np.array(resolutions) / resolutions[0]) ** -2.0
ax.loglog(resolutions, guide, "k--", lw=1, label="slope -2")
ax.set_xticks(resolutions, labels=[str(n) for n in resolutions])
ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
ax.set_xlabel("n")
ax.set_ylabel("L1 density error")
ax.legend()
fig.savefig("acoustic_convergence.png", dpi=110)
print("wrote acoustic_convergence.png")
