"""The regression's reports: `regress.md` (Markdown, next to the PNGs) and `regress.html`
(self-contained: the plots are embedded, so the one file can be archived by CI)."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .baseline import Changed
from .results import ScenarioResult

STATUS = {"pass": "PASS", "fail": "FAIL", "skip": "skip"}


def plot_baseline_diff(path: Path, name: str, changed: Changed) -> Path:
    """For each changed signal: the baseline's envelope (min to max per interval), its
    tolerance band and this run; below, how far the run leaves the envelope, against
    the tolerance (the check also allows the time tube of [expect.tolerance])."""
    n = len(changed)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.4 * n), squeeze=False)
    for row, (key, (starts, lo, hi, t, v, tol)) in enumerate(changed.items()):
        a, d = axes[row]
        a.fill_between(starts, lo - tol, hi + tol, step="post", alpha=0.15, lw=0, color="tab:blue",
                       label=f"tolerance +- {tol:g}")
        a.fill_between(starts, lo, hi, step="post", alpha=0.35, lw=0, color="tab:blue", label="baseline (min-max)")
        a.plot(t, v, lw=0.8, c="tab:orange", label="this run")
        a.set(ylabel=key, title=f"{name}: {key}")
        a.legend(fontsize=7)
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, starts.size - 1)
        d.plot(t, np.maximum(v - hi[idx], 0) + np.minimum(v - lo[idx], 0), lw=0.9, c="tab:red")
        d.axhline(0, c="gray", lw=0.5)
        for y in (tol, -tol):
            d.axhline(y, c="tab:blue", lw=0.8, ls="--")
        d.set(ylabel=f"outside, {key}", title=f"beyond the envelope (tolerance +- {tol:g})")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _counts(results: Sequence[ScenarioResult]) -> tuple[int, int]:
    return sum(r.ok for r in results), len(results)


def markdown(out: Path, suite: str, bus: str, results: Sequence[ScenarioResult]) -> Path:
    good, n = _counts(results)
    lines = [f"# Regression: {suite} ({bus} bus)", "",
             f"**{good} of {n} scenarios pass.**", "",
             "| scenario | result | criteria failed | run |", "|---|---|---|---|"]
    for r in results:
        failed = "error: " + r.error if r.error else ", ".join(v.name for v in r.failures) or "-"
        lines.append(f"| {r.name} | {'PASS' if r.ok else 'FAIL'} | {failed} | [{r.out_dir.name}]({r.out_dir.name}/) |")
    for r in results:
        lines += ["", f"## {r.name}: {'PASS' if r.ok else 'FAIL'}", "", f"`{r.path}` on `{r.bus}`", ""]
        if r.error:
            lines += [f"Error: {r.error}", ""]
        if r.baseline_written:
            lines += [f"Baseline written: `{r.baseline_written}`", ""]
        lines += ["| criterion | result | detail |", "|---|---|---|"]
        lines += [f"| {v.name} | {STATUS[v.status]} | {v.detail.replace('|', '/')} |" for v in r.verdicts]
        for title, png in r.plots:
            lines += ["", f"![{title}]({png.relative_to(out).as_posix()})"]
    path = out / "regress.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _img(png: Path) -> str:
    data = base64.b64encode(png.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(png.stem)}" src="data:image/png;base64,{data}">'


CSS = """body{font-family:sans-serif;margin:2em;max-width:80em}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.2em .5em;text-align:left;vertical-align:top}.pass{color:#070}
.fail{color:#b00;font-weight:bold}.skip{color:#777}img{max-width:100%}"""


def html_report(out: Path, suite: str, bus: str, results: Sequence[ScenarioResult]) -> Path:
    good, n = _counts(results)
    e = html.escape
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Regression {e(suite)}</title>"
             f"<style>{CSS}</style></head><body>",
             f"<h1>Regression: {e(suite)} ({e(bus)} bus)</h1>",
             f"<p class='{'pass' if good == n else 'fail'}'>{good} of {n} scenarios pass.</p>",
             "<table><tr><th>scenario</th><th>result</th><th>criteria failed</th></tr>"]
    for r in results:
        failed = "error: " + r.error if r.error else ", ".join(v.name for v in r.failures) or "-"
        cls = "pass" if r.ok else "fail"
        parts.append(f"<tr><td><a href='#{e(r.name)}'>{e(r.name)}</a></td><td class='{cls}'>"
                     f"{'PASS' if r.ok else 'FAIL'}</td><td>{e(failed)}</td></tr>")
    parts.append("</table>")
    for r in results:
        cls = "pass" if r.ok else "fail"
        parts.append(f"<h2 id='{e(r.name)}'>{e(r.name)}: <span class='{cls}'>{'PASS' if r.ok else 'FAIL'}</span></h2>"
                     f"<p><code>{e(str(r.path))}</code> on <code>{e(r.bus)}</code></p>")
        if r.error:
            parts.append(f"<p class='fail'>Error: {e(r.error)}</p>")
        parts.append("<table><tr><th>criterion</th><th>result</th><th>detail</th></tr>")
        parts += [f"<tr><td>{e(v.name)}</td><td class='{v.status}'>{STATUS[v.status]}</td><td>{e(v.detail)}</td></tr>"
                  for v in r.verdicts]
        parts.append("</table>")
        parts += [f"<h3>{e(title)}</h3>{_img(png)}" for title, png in r.plots if png.is_file()]
    parts.append("</body></html>")
    path = out / "regress.html"
    path.write_text("\n".join(parts))
    return path
