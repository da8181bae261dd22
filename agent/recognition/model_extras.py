"""The schema of a model manifest's ``extras``: what the online agent reads from a model.

``manifest.yaml``'s ``extras`` holds the values later stages learned at training (the feature
set, the spotters' tables, the fusion rules). This module is the one place that says what is
valid there: types, finiteness, ranges, table shapes and cross-references to the classifier
(its classes, codebook size, states, feature count). :func:`Extras.from_manifest` either
returns the validated values or raises :class:`~agent.recognition.model_files.ModelFileError`
with one line naming the key path, e.g.
``manifest.yaml: extras.spotting.mean_frames: missing class 3``.

It lives beside ``model_files.py`` because it is part of the model file format (the manifest's
``extras`` key), not of any one stage; the stages' own ``from_manifest`` constructors run after
it as a second check.

Bounds (constants below) keep every table to what the decoders can hold in memory and process
per frame in bounded time; the bundled model sits well inside all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.recognition.extras_checks import (
    _OBSERVATIONS,
    MAX_DEPTH_WEIGHT,
    ONLINE_CLASSES,
    _Bad,
    _boolean,
    _copy,
    _fail,
    _mapping,
    _number,
    _short,
    _table,
)
from agent.recognition.extras_spotting import FeatureExtras, SpottingExtras
from agent.records import MAX_LABEL, N_GESTURES

from .model_manifest import ModelFileError


def _paper_rule(path: str, d) -> dict:
    _mapping(
        path,
        d,
        ("method", "threshold_keep_per_frame", "threshold_switch_per_frame", "shared_threshold", "reject_to"),
    )
    out = {}
    for k in d:
        if k == "method":
            out[k] = d[k]
        elif k in ("threshold_keep_per_frame", "threshold_switch_per_frame"):
            out[k] = _number(f"{path}.{k}", d[k], allow_inf=True)
        elif k == "shared_threshold":
            out[k] = _boolean(f"{path}.{k}", d[k])
        elif k == "reject_to":
            if d[k] not in ("none", "runner_up"):
                raise _fail(f"{path}.{k}", f"must be 'none' or 'runner_up', got {_short(d[k])}")
            out[k] = d[k]
    return out


def _naive_bayes_rule(path: str, d) -> dict:
    _mapping(path, d, ("method", "depth_weight", "p_moving_given_gesture", "smoothing"))
    out = {}
    for k in d:
        if k == "method":
            out[k] = d[k]
        elif k == "depth_weight":
            out[k] = _number(f"{path}.{k}", d[k], 0.0, MAX_DEPTH_WEIGHT)
        elif k == "p_moving_given_gesture":
            out[k] = _table(f"{path}.{k}", d[k], (N_GESTURES,), 0.0, 1.0, lo_open=True, hi_open=True).tolist()
        elif k == "smoothing":
            out[k] = _number(f"{path}.{k}", d[k], 0.0, 1e6, lo_open=True)
    return out


def _graded_bayes_rule(path: str, d) -> dict:
    p_keys = tuple(f"p_{name}_given_gesture" for name in _OBSERVATIONS)
    _mapping(path, d, ("method", "depth_weight", "moving_share_threshold") + p_keys + ("smoothing",))
    out = {}
    for k in d:
        if k == "method":
            out[k] = d[k]
        elif k == "depth_weight":
            out[k] = _number(f"{path}.{k}", d[k], 0.0, MAX_DEPTH_WEIGHT)
        elif k == "moving_share_threshold":
            out[k] = _number(f"{path}.{k}", d[k], 0.0, 1.0, allow_inf=True)
        elif k in p_keys:
            out[k] = _table(f"{path}.{k}", d[k], (N_GESTURES,), 0.0, 1.0, lo_open=True, hi_open=True).tolist()
        elif k == "smoothing":
            out[k] = _number(f"{path}.{k}", d[k], 0.0, 1e6, lo_open=True)
    s = np.sum([out[k] for k in p_keys], axis=0)
    bad = np.abs(s - 1.0) > 1e-9  # the rule's own tolerance
    if bad.any():
        g = int(np.argmax(bad)) + 1
        raise _fail(path, f"P(still) + P(brief) + P(sustained) of G{g} sums to {float(s[g - 1]):.9g}, not 1")
    return out


_RULES = {"paper": _paper_rule, "naive_bayes": _naive_bayes_rule, "graded_bayes": _graded_bayes_rule}


@dataclass(frozen=True)
class FusionExtras:
    """``extras.fusion``: named rules (``method`` picks the kind) and the one the agent ``use``\\s.

    rules : name -> validated rule mapping (what :func:`agent.fusion.fusion_from_manifest` takes)
    use : the rule the agent applies (absent in the manifest: ``"paper"``, the runtime's default)
    """

    rules: dict
    use: str = "paper"
    use_given: bool = True
    _order: tuple = ()

    @classmethod
    def from_manifest(cls, d, path: str = "extras.fusion") -> FusionExtras:
        if not isinstance(d, dict):
            raise _fail(path, f"must be a mapping, got {type(d).__name__}")
        rules = {}
        for name, rule in d.items():
            if not isinstance(name, str):
                raise _fail(path, f"has a non-string key {_short(name)}")
            if name == "use":
                continue
            where = f"{path}.{name}"
            if not isinstance(rule, dict):
                raise _fail(
                    where, f"must be a fusion rule (a mapping with 'method'), got {type(rule).__name__}"
                )
            method = rule.get("method")
            if method not in _RULES:
                raise _fail(
                    f"{where}.method", f"is {_short(method)}, must be one of {', '.join(map(repr, _RULES))}"
                )
            rules[name] = _RULES[method](where, rule)
            _build_rule(where, rules[name])
        use = d.get("use", "paper")
        if not isinstance(use, str) or use not in rules:
            raise _fail(
                f"{path}.use",
                f"is {_short(use)}, must name one of the rules given ({', '.join(rules) or 'none'})",
            )
        return cls(rules, use, "use" in d, tuple(d))

    def rule(self, name: str | None = None):
        """The fusion rule object ``name`` (default: :attr:`use`)."""
        return _build_rule(f"extras.fusion.{name or self.use}", self.rules[name or self.use])

    def to_manifest(self) -> dict:
        parts = {k: _copy(v) for k, v in self.rules.items()}
        if self.use_given:
            parts["use"] = self.use
        order = self._order or tuple(parts)
        return {k: parts[k] for k in order}


def _build_rule(path: str, rule: dict):
    from agent.fusion.late import fusion_from_manifest

    try:
        return fusion_from_manifest(rule)
    except (ValueError, TypeError) as exc:
        raise _fail(path, str(exc).splitlines()[0]) from None


@dataclass(frozen=True)
class Extras:
    """A model manifest's ``extras``, validated for the online agent.

    Build with :meth:`from_manifest`; :meth:`to_manifest` gives the plain mapping back (equal to
    the input for a manifest written by ``tools/train_offline.py``).
    """

    features: FeatureExtras
    spotting: SpottingExtras
    fusion: FusionExtras
    _order: tuple = ()

    @classmethod
    def from_manifest(
        cls,
        d,
        classes,
        *,
        n_features: int | None = None,
        n_symbols: int | None = None,
        n_states: int | None = None,
    ) -> Extras:
        """Validate ``extras`` against the classifier it belongs to.

        Parameters
        ----------
        d : the manifest's ``extras`` mapping
        classes : the classifier's classes (the online agent needs 0..5, then any added gestures)
        n_features, n_symbols, n_states : the classifier's feature count, codebook size (K) and
            HMM states, cross-checked when given

        Raises
        ------
        ModelFileError
            One line, ``manifest.yaml: extras.<key path>: <problem>``.
        """
        try:
            return cls._parse(d, classes, n_features, n_symbols, n_states)
        except _Bad as exc:
            raise ModelFileError(f"manifest.yaml: {exc}") from None
        except RecursionError:
            raise ModelFileError("manifest.yaml: extras: nested too deeply") from None

    @classmethod
    def _parse(cls, d, classes, n_features, n_symbols, n_states) -> Extras:
        cl = list(classes) if not isinstance(classes, np.ndarray) else classes.tolist()
        added = cl[len(ONLINE_CLASSES) :]
        if (
            any(isinstance(c, bool) or not isinstance(c, int) for c in cl)
            or tuple(cl[: len(ONLINE_CLASSES)]) != ONLINE_CLASSES
            or any(not N_GESTURES < c <= MAX_LABEL for c in added)
            or sorted(set(added)) != added
        ):
            raise _fail(
                "classes",
                f"the online agent needs the null class 0 and gestures 1..{N_GESTURES} "
                f"(then added gestures up to {MAX_LABEL}, ascending), "
                f"got {_short(cl) if len(cl) > 12 else cl}",
            )
        _mapping("extras", d, ("features", "spotting", "fusion"))
        classes = tuple(int(c) for c in cl)
        features = FeatureExtras.from_manifest(d["features"], n_features)
        spotting = SpottingExtras.from_manifest(d["spotting"], classes, n_symbols, n_states)
        fusion = FusionExtras.from_manifest(d["fusion"])
        return cls(features, spotting, fusion, tuple(d))

    def to_manifest(self) -> dict:
        parts = {
            "features": self.features.to_manifest(),
            "spotting": self.spotting.to_manifest(),
            "fusion": self.fusion.to_manifest(),
        }
        order = self._order or tuple(parts)
        return {k: parts[k] for k in order}


def check_constructs(extras: Extras, classifier) -> None:
    """Build every online component the extras configure over ``classifier`` (the three
    spotters, every fusion rule, the feature stream, the hands' speed): what the agent builds at
    start-up, so a model that passes cannot fail there.

    Raises
    ------
    ModelFileError
        One line naming the section a component refused.
    """
    from agent.feature_stream import FeatureStream
    from agent.spotting import HandMotion, NetworkSpotter, WindowSpotter, spotter_from_manifest

    classes = classifier.classes_.astype(int)
    sp = extras.spotting
    fps = extras.features.fps or 15.0
    steps = (
        # the claw points are the cell's, given at start-up; any points build the same stream
        ("extras.features", lambda: FeatureStream(extras.features.name, fps, claws_m=((0, 0, 0), (0, 0, 0)))),
        (
            "extras.spotting",
            lambda: NetworkSpotter(
                classifier.bank_,
                classes,
                sp.mean_frames_of(classes),
                dict(sp.null_thresholds),
                fps,
                sp.spotter_params(),
            ),
        ),
        (
            "extras.spotting",
            lambda: WindowSpotter(
                classifier.bank_, classes, dict(sp.null_thresholds), fps, sp.spotter_params()
            ),
        ),
        (
            "extras.spotting.segmental",
            lambda: spotter_from_manifest(
                classifier, sp.segmental.to_manifest(), dict(sp.null_thresholds), fps
            ),
        ),
    )
    for where, build in steps:
        try:
            obj = build()
            mm = getattr(obj, "motion", None)
            if mm is not None and hasattr(mm, "window_frames"):
                HandMotion(mm.window_frames, mm.edges_m_s, fps, mm.per_hand)
        except (ValueError, TypeError, IndexError, KeyError) as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ModelFileError(f"manifest.yaml: {where}: refused by the agent ({msg})") from None
    for name in extras.fusion.rules:
        try:
            extras.fusion.rule(name)
        except _Bad as exc:
            raise ModelFileError(f"manifest.yaml: {exc}") from None
