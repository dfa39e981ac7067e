"""The documented gaps: metrics that miss their tolerance against an experiment with the library's
defaults, the figure this version documents for each, and why (``docs/validation.md``, *Documented gaps*).

``warp-pcisph validate`` gives each metric a status: ``pass``; ``gap`` (a documented miss, no worse
than its documented figure by more than its margin); ``FAIL`` (a regression: a miss with no documented
figure, or one worse than the documented figure by more than the margin). It exits 1 on a regression;
with ``--strict`` on any miss. The tolerances stay what they are: a gap is reported, never passed.
"""

from __future__ import annotations

from dataclasses import dataclass

DOC = "docs/validation.md#documented-gaps"
MARGIN = 0.10
"""A miss up to 10 % worse than its documented figure is the same gap (thread counts give the same bits;
a build that changes only the rounding order of a sum moves the figures by a few per cent)."""

SURGE = ("the fine front converges to the inviscid front, which runs ahead of the experiment by what the "
         "gate release costs it (no gate is modelled)")
SURGE2D = ("a true 2D column at these spacings is still converging (observed order 0.87); its front runs "
           "ahead of the experiment as the 3D slab's does")
P1 = ("the box pressure at the first impact alternates between frames at coarse spacings (the water bounces "
      "off the box face) and settles on the measured plateau from 1 cm")


@dataclass(frozen=True)
class Gap:
    """A metric (``case`` and the start of its name) that misses its tolerance by a documented amount.

    ``documented`` is the value this version documents (in the metric's own units); ``margin`` the
    relative worsening still counted as the same gap; ``reason`` one line of physics.
    """

    case: str
    prefix: str
    documented: float
    reason: str
    margin: float = MARGIN

    def limit(self, op: str) -> float:
        """The value beyond which the metric is a regression (above for ``<=``, below for ``>=``)."""
        slack = self.margin * max(abs(self.documented), 1e-12)
        return self.documented + slack if op != ">=" else self.documented - slack


GAPS: tuple[Gap, ...] = (
    # --quick: dam break a/s = 5 / 10 / 20, 2D a/s = 10 / 20 / 40, SPHERIC Test 2 at 0.05 m
    Gap("surge_front", "MAE Z/a vs a=1.125in, a/s=20", 0.2093, SURGE),
    Gap("surge_front", "max |error| Z/a, a/s=20", 0.5752, SURGE),
    Gap("surge_front", "front change M->M/2 over change 2M->M", 0.5131, SURGE),
    Gap("spheric2", "|P1 first-impact peak / measured - 1|, s=0.05", 3.869, P1),
    Gap("spheric2", "|P1 peak time - measured|, s=0.05", 0.115, P1),
    Gap("spheric2", "P1 total variation / measured (0-0.6 s), s=0.05", 14.99, P1),
    Gap("surge_front_2d", "MAE Z/a vs a=1.125in, a/s=40", 0.3814, SURGE2D),
    Gap("surge_front_2d", "max |error| Z/a, a/s=40", 0.9023, SURGE2D),
    Gap("surge_front_2d", "MAE(medium) - MAE(coarse)", 0.1845, SURGE2D),
    Gap("surge_front_2d", "front change M->M/2 over change 2M->M", 0.5579, SURGE2D),
    # full: dam break a/s = 7.5 / 15 / 30, 2D a/s = 25 / 50 / 100, SPHERIC Test 2 at 0.02 m
    Gap("surge_front", "MAE Z/a vs a=1.125in, a/s=30", 0.264, SURGE),
    Gap("surge_front", "max |error| Z/a, a/s=30", 0.681, SURGE),
    Gap("surge_front", "MAE(medium) - MAE(coarse)", 0.042, SURGE),
    Gap("surge_front_2d", "MAE Z/a vs a=1.125in, a/s=100", 0.465, SURGE2D),
    Gap("surge_front_2d", "max |error| Z/a, a/s=100", 1.08, SURGE2D),
    Gap("spheric2", "|P1 first-impact peak / measured - 1|, s=0.02", 1.04, P1),
)


def find_gap(case: str, name: str, gaps: tuple[Gap, ...] = GAPS) -> Gap | None:
    """The documented gap of a metric, or None."""
    return next((g for g in gaps if g.case == case and name.startswith(g.prefix)), None)


def status(metric, gaps: tuple[Gap, ...] = GAPS) -> tuple[str, Gap | None]:
    """``("pass" | "gap" | "FAIL", the gap or None)`` of a :class:`~warp_pcisph.validation.metrics.Metric`."""
    if metric.passed:
        return "pass", None
    gap = find_gap(metric.case, metric.name, gaps)
    v = metric.value
    if gap is None or v is None or v != v:
        return "FAIL", gap
    worse = v > gap.limit(metric.op) if metric.op != ">=" else v < gap.limit(metric.op)
    return ("FAIL" if worse else "gap"), gap


def exit_code(metrics, strict: bool = False, gaps: tuple[Gap, ...] = GAPS) -> int:
    """1 when a metric regressed (or, with ``strict``, missed at all), else 0."""
    states = [status(m, gaps)[0] for m in metrics]
    return int("FAIL" in states or (strict and "gap" in states))
