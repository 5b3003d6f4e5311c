"""Probabilities and the conformal set of a goal decision (KnowNo: Ren et al., CoRL 2023,
"Robots that ask for help: uncertainty alignment for large language model planners").

The meaning terms' scores (agent.goal.terms), each as a log share over its own options, are
weighed and summed; the grounders' evidence (agent.goal.grounders) adds a bonus to the objects
it proposes; a softmax at a fitted temperature gives a probability per candidate (the room's
objects and "none"). With the nonconformity 1 - p(truth) on a calibration split, q̂ is its
ceil((n + 1) c) / n quantile for a coverage c, and the prediction set is every candidate with
p >= 1 - q̂: it holds the truth at least c of the time on cases like the calibration ones
(split conformal prediction). One candidate in the set: drive. Several: ask. Only "none": refuse.

A calibration is data: `calibration/<model>.json` (shipped, fitted by `bench calibrate`), or the
user's own in ~/.config/llmnav-local/calibration/. A model without one uses `default.json`, and
the decision's trace says so.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from llmnav_local.errors import UserError
from llmnav_local.paths import data_path

NONE = "none"
MAX_OFFERED = 3  # a person is asked about at most this many objects ("The A, the B or the C?")
USER_DIR = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config") / "llmnav-local" / "calibration"


@dataclass(frozen=True)
class Calibration:
    weights: dict = field(default_factory=lambda: {"interpret": 1.0, "aside": 2.0, "need": 1.0})
    evidence: dict = field(default_factory=lambda: {"use": 3.0, "kind": 2.0})  # grounder -> logit bonus
    temperature: float = 1.0
    none_bias: float = 0.0
    qhat: float = 0.9  # the set: every candidate with p >= 1 - qhat
    coverage: float = 0.9
    n: int = 0  # calibration cases q̂ came from (0: not fitted)
    model: str = "default"
    source: str = "built-in"  # the file it was read from
    # the calibration cases' nonconformity scores, so another coverage needs no refit (--coverage)
    scores: tuple = ()

    def with_coverage(self, coverage: float, nonconformity: list[float] | None = None) -> Calibration:
        """The same calibration at another coverage: q̂ from `nonconformity` (default: its own scores)."""
        scores = tuple(sorted(round(v, 5) for v in (self.scores if nonconformity is None else nonconformity)))
        if not scores:
            raise UserError(f"the calibration {self.source} keeps no calibration scores, so its coverage "
                            f"cannot be changed; fit one with `llmnav-local bench calibrate`")
        return replace(self, qhat=conformal_qhat(list(scores), coverage), coverage=coverage, n=len(scores),
                       scores=scores)

    def as_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "source"}
        out["scores"] = list(self.scores)
        return out


def log_shares(values: list[float]) -> list[float]:
    top = max(values)
    z = top + math.log(sum(math.exp(v - top) for v in values))
    return [v - z for v in values]


def logits(cal: Calibration, terms: dict[str, list], evidence: dict[str, set[int]], k: int) -> list[float]:
    """Per candidate (k objects, then "none"): the weighed log shares of each term, the grounders'
    bonuses and the none bias. A term with None for "none" (the need share) gives "none" the
    share of an average object."""
    out = [0.0] * (k + 1)
    for name, scores in terms.items():
        w = cal.weights.get(name, 0.0)
        if not w or scores is None:
            continue
        objs = log_shares([float(v) for v in scores[:k]]) if scores[k] is None else None
        shares = objs + [-math.log(k)] if objs is not None else log_shares([float(v) for v in scores])
        out = [o + w * s for o, s in zip(out, shares)]
    for name, idx in evidence.items():
        for i in idx:
            out[i] += cal.evidence.get(name, 0.0)
    out[k] += cal.none_bias
    return out


def probabilities(values: list[float], temperature: float) -> list[float]:
    t = max(temperature, 1e-6)
    return [math.exp(v) for v in log_shares([v / t for v in values])]


def prediction_set(probs: list[float], names: list[str], qhat: float) -> list[str]:
    """The candidates with p >= 1 - q̂, likeliest first; never empty (the likeliest alone)."""
    order = sorted(range(len(probs)), key=lambda i: -probs[i])
    chosen = [names[i] for i in order if probs[i] >= 1.0 - qhat]
    return chosen or [names[order[0]]]


def conformal_qhat(nonconformity: list[float], coverage: float) -> float:
    """The ceil((n + 1) c) / n empirical quantile of the calibration nonconformity scores."""
    if not 0.0 < coverage < 1.0:
        raise UserError(f"coverage must be between 0 and 1, got {coverage}")
    scores = sorted(nonconformity)
    n = len(scores)
    if n == 0:
        raise UserError("no calibration cases to compute the conformal threshold from")
    rank = math.ceil((n + 1) * coverage)
    return 1.0 if rank > n else scores[rank - 1]


def calibration_file(model: str) -> Path | None:
    """The user's calibration for a model, else the shipped one, else None."""
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in model)[:100] or "default"
    for folder in (USER_DIR, _shipped()):
        if folder is not None and (folder / f"{safe}.json").is_file():
            return folder / f"{safe}.json"
    return None


def _shipped() -> Path | None:
    try:
        return data_path("calibration")
    except FileNotFoundError:
        return None


def load_calibration(model: str, coverage: float | None = None) -> Calibration:
    """The model's calibration, else the default one (say so in the trace: `model` = "default");
    with `coverage`, its threshold for that coverage."""
    path = calibration_file(model) or calibration_file("default")
    cal = Calibration() if path is None else read_calibration(path)
    return cal if coverage is None else cal.with_coverage(coverage)


def read_calibration(path: Path) -> Calibration:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"calibration file {path} cannot be read: {exc}") from None
    try:
        cal = Calibration(weights={str(k): float(v) for k, v in data["weights"].items()},
                          evidence={str(k): float(v) for k, v in data["evidence"].items()},
                          temperature=float(data["temperature"]), none_bias=float(data["none_bias"]),
                          qhat=float(data["qhat"]), coverage=float(data["coverage"]), n=int(data.get("n", 0)),
                          model=str(data.get("model", path.stem)), source=str(path),
                          scores=tuple(float(v) for v in data.get("scores", ())))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"calibration file {path}: bad or missing field ({exc})") from None
    if not (0.0 <= cal.qhat <= 1.0 and 0.0 < cal.coverage < 1.0 and cal.temperature > 0):
        raise UserError(f"calibration file {path}: qhat in [0, 1], coverage in (0, 1), temperature > 0")
    return cal


def write_calibration(path: Path, cal: Calibration) -> None:
    from llmnav_local.fileio import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(cal.as_dict(), indent=1) + "\n")
