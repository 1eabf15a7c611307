"""Plots: clearance and barrier value over time per trial (paper Figs. 4–7),
construction time against risk (paper Fig. 3). matplotlib with the Agg
backend (no display needed)."""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_trials(results, out: dict, path: str) -> None:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r in results:
        tr = r.trace
        if tr is None or tr.t.size == 0:
            continue
        lw = 0.8 if r.success else 1.4
        a1.plot(tr.t, tr.clearance * 1e3, lw=lw, alpha=0.8)
        a2.plot(tr.t, tr.barrier * 1e3, lw=lw, alpha=0.8)
    a1.axhline(0.0, color="k", lw=0.8)
    margin = out.get("config", {}).get("margin")
    if margin:
        a1.axhline(margin * 1e3, color="gray", ls="--", lw=0.8, label=f"margin {margin * 1e3:g} mm")
        a1.legend(loc="upper right")
    a1.set_ylabel("true clearance h (mm)")
    a1.set_ylim(-20, 60)
    a2.set_ylabel("barrier b(q_k) (mm)")
    a2.set_xlabel("time (s)")
    s = out["summary"]
    a1.set_title(f"{out['scene']} / {out['method']}: {s['success_rate'] * 100:.0f}% success, "
                 f"min clearance {s['min_clearance_m'] * 1e3:.2f} mm")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_timing(res: dict, path: str, tolerance: float = 1e-5) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    rows = [r for r in res["rows"] if r["tolerance"] == tolerance]
    for structure, mk in (("aligned", "o"), ("full", "s")):
        rr = [r for r in rows if r.get("structure") == structure]
        if not rr:
            continue
        risk = np.array([r["risk"] for r in rr])
        med = np.array([r["construction_ms_median"] for r in rr])
        lo = med - np.array([r["construction_ms_min"] for r in rr])
        hi = np.array([r["construction_ms_max"] for r in rr]) - med
        ax.errorbar(risk, med, yerr=[lo, hi], marker=mk, capsize=3, label=f"BarrierBuilder ({structure})")
        ax.plot(risk, [r["cvxpy_ms_median"] for r in rr], marker=mk, ls=":",
                label=f"CVXPY per scenario ({structure})")
        if all("cvxpy_vectorised_ms_median" in r for r in rr):
            ax.plot(risk, [r["cvxpy_vectorised_ms_median"] for r in rr], marker=mk, ls="-.",
                    mfc="none", label=f"CVXPY vectorised ({structure})")
    pr = sorted({(r["risk"], r["paper_ms"]) for r in rows if r.get("paper_ms")})
    if pr:
        ax.plot([p[0] for p in pr], [p[1] for p in pr], "k--", label="paper Table II (other machine)")
    ax.set_yscale("log")
    ax.set_xlabel("risk ε (N = 1513 … 138)")
    ax.set_ylabel("construction time (ms)")
    ax.invert_xaxis()
    ax.set_title(f"SCSOS-CBF construction, tolerance {tolerance:g} (min/median/max)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
