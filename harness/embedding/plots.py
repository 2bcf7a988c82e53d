"""The figures of ``attractor-dob embed`` (matplotlib; the caller passes ``plt``): the delay, the
dimension, the validation and the reconstructed attractor."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_delay", "plot_dimension", "plot_validation", "plot_attractor", "save_figure"]


def plot_delay(rec, title, plt):
    """The figure of mutual information and autocorrelation vs delay, the chosen delay."""
    mi, ac = rec.mutual_information, rec.autocorrelation
    fig, ax = plt.subplots(figsize=(7, 4.2))
    delay = mi.lags * rec.Ts
    ax.plot(delay, mi.ami, color="C0", label="mutual information")
    ax.axvline(rec.tau, color="C3", ls="--", lw=1, label=f"chosen tau = {rec.tau:g} s")
    ax.set_xlabel("delay (s)")
    ax.set_ylabel("average mutual information (nats)")
    ax2 = ax.twinx()
    ax2.plot(ac.lags * rec.Ts, ac.acf, color="C2", alpha=0.7, label="autocorrelation")
    ax2.axhline(0.0, color="C2", lw=0.5)
    ax2.set_ylabel("autocorrelation", color="C2")
    ax2.set_ylim(-1.05, 1.05)
    handles = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(f"Delay by the {rec.delay_rule}" + title, fontsize=9)
    return fig


def plot_dimension(rec, title, plt):
    """The figure of false nearest neighbours and Cao's E1/E2 vs dimension."""
    fnn, cao = rec.fnn, rec.cao
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction, 1e-4), "o-", label="either test")
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction_distance, 1e-4), "s--", ms=4,
                label=f"distance ratio > {fnn.rtol:g}")
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction_size, 1e-4), "^--", ms=4,
                label=f"size > {fnn.atol:g} std")
    a1.axhline(fnn.threshold, color="k", lw=0.8, ls=":", label=f"threshold {fnn.threshold:g}")
    a1.axvline(fnn.dim, color="C3", ls="--", lw=1)
    a1.set_xlabel("embedding dimension")
    a1.set_ylabel("fraction of false nearest neighbours (floored at 1e-4)")
    a1.set_title(f"FNN (Kennel), delay {fnn.lag} samples: q = {fnn.dim}", fontsize=9)
    a1.legend(fontsize=7)
    a2.plot(cao.dims, cao.E1, "o-", label="E1")
    a2.plot(cao.dims, cao.E2, "s-", label="E2")
    a2.axhline(cao.threshold, color="k", lw=0.8, ls=":", label=f"E1 threshold {cao.threshold:g}")
    a2.axvline(cao.dim, color="C3", ls="--", lw=1)
    a2.set_xlabel("embedding dimension")
    a2.set_ylabel("E1, E2")
    a2.set_title(f"Cao: q = {cao.dim}" + ("" if cao.deterministic else " (E2 ~ 1: random?)"),
                 fontsize=9)
    a2.legend(fontsize=7)
    for a in (a1, a2):
        a.set_xticks(fnn.dims)
    fig.suptitle("Dimension" + title, fontsize=9)
    return fig


def plot_validation(rec, title, plt):
    """The figure of one-step validation NRMSE vs q and vs N."""
    val = rec.validation
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    if val is not None:
        a1.semilogy(val.qs, val.nrmse_vs_q(), "o-", label="best over N, ridge")
        a1.axhline(val.persistence, color="k", lw=0.8, ls=":", label="persistence d(k)")
        a1.axvline(val.q, color="C3", ls="--", lw=1, label=f"chosen q = {val.q}")
        a1.set_xticks(val.qs)
        iq = val.qs.index(val.q)
        for ir, r in enumerate(val.ridges):
            a2.semilogy(val.Ns, val.nrmse[iq, :, ir], "o-", label=f"ridge {r:g}")
        a2.axvline(val.N, color="C3", ls="--", lw=1, label=f"chosen N = {val.N}")
        a2.set_xticks(val.Ns)
        a1.legend(fontsize=7)
        a2.legend(fontsize=7)
        a2.set_title(f"at q = {val.q}, tau = {val.tau:g} s", fontsize=9)
    else:
        a1.text(0.5, 0.5, "validation skipped", ha="center", transform=a1.transAxes)
    a1.set_xlabel("embedding dimension q")
    a1.set_ylabel("one-step NRMSE (rolling origin)")
    a2.set_xlabel("neighbours N")
    a2.set_ylabel("one-step NRMSE (rolling origin)")
    fig.suptitle("Validation: online one-step prediction on the last half" + title, fontsize=9)
    return fig


def plot_attractor(rec, x, title, plt):
    """The figure of the reconstructed attractor [d(k), d(k-L), d(k-2L)] in 3-D."""
    from dobcore.embedding import delay_embed
    emb = delay_embed(x, 3, rec.lag)
    fig = plt.figure(figsize=(6, 5.5))
    ax = fig.add_subplot(projection="3d")
    k = np.arange(emb.shape[0])
    ax.scatter(emb[:, 0], emb[:, 1], emb[:, 2], c=k, s=1.5, cmap="viridis")
    ax.plot(emb[:, 0], emb[:, 1], emb[:, 2], lw=0.2, color="0.5", alpha=0.5)
    ax.set_xlabel("d(k)")
    ax.set_ylabel(f"d(k - {rec.lag})")
    ax.set_zlabel(f"d(k - {2 * rec.lag})")
    ax.set_title(f"Reconstructed attractor, tau = {rec.tau:g} s (colour: time)" + title,
                 fontsize=9)
    return fig


def save_figure(fig, path: Path, plt) -> Path:
    """Save ``fig`` at ``path`` (110 dpi, tight layout), close it; the path."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
