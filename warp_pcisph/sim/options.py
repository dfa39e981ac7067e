"""Settings of a scene by dotted name: ``pcisph.eta``, ``settle.duration``, ``gravity``.

Every scalar field of a :class:`~warp_pcisph.sim.scene.Scene` and of its option dataclasses
(``pcisph``, ``wcsph``, ``boundary``, ``time``, ``settle``) is a setting; geometry (tank, blocks,
obstacles, meshes, emitters, sinks, motions) is built by the scene script and is not.
``warp-pcisph run --set KEY=VALUE`` parses a value from text by the field's declared type
(:func:`set_setting`); the scene's ``validate()`` then checks it as it checks the Python API,
naming the field. ``warp-pcisph run SCENE --settings`` lists them (:func:`settings`).
"""

from __future__ import annotations

import dataclasses
import math
import typing

from ..errors import InputError

NOT_SETTINGS = {"dim": "set it in the scene script (Scene(dim=2, ...)), before the geometry",
                "description": "the scene script's text"}
"""Scalar fields that are not settings, with the reason."""
TRUE, FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def _hints(obj) -> dict:
    return typing.get_type_hints(type(obj))


def _is_group(value) -> bool:
    """An option group: a config dataclass with ``validate()`` (geometry such as the tank's Box is not)."""
    return (dataclasses.is_dataclass(value) and not isinstance(value, type)
            and callable(getattr(value, "validate", None)))


def _scalar_kind(hint) -> tuple[str, bool] | None:
    """(kind, optional) of a settable type hint: kind in bool, int, float, str, vec; None otherwise."""
    args = typing.get_args(hint)
    optional = type(None) in args
    if optional:
        rest = [a for a in args if a is not type(None)]
        hint = rest[0] if len(rest) == 1 else hint
    if hint in (bool, int, float, str):
        return hint.__name__, optional
    if typing.get_origin(hint) is tuple and all(a is float for a in typing.get_args(hint)):
        return "vec", optional
    return None


def settings(scene) -> dict[str, object]:
    """Every setting of ``scene``: dotted name -> current value, in declaration order."""
    out: dict[str, object] = {}

    def walk(obj, prefix: str) -> None:
        hints = _hints(obj)
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            key = prefix + f.name
            if _is_group(value):
                walk(value, key + ".")
            elif f.name not in NOT_SETTINGS and _scalar_kind(hints.get(f.name)) is not None:
                out[key] = value

    walk(scene, "")
    for name in _registered_methods(scene):  # registered methods without a field of their own
        walk(getattr(scene, name), name + ".")
    return out


def _registered_methods(scene) -> list[str]:
    from ..solvers import METHODS

    fields = {f.name for f in dataclasses.fields(scene)}
    return [m for m in METHODS if m not in fields]


def _parse(key: str, kind: str, optional: bool, text: str):
    t = text.strip()
    if optional and t.lower() == "none":
        return None
    try:
        if kind == "bool":
            if t.lower() in TRUE:
                return True
            if t.lower() in FALSE:
                return False
            raise ValueError
        if kind == "int":
            return int(t)
        if kind == "float":
            v = float(t)
            if not math.isfinite(v):
                raise ValueError
            return v
        if kind == "vec":
            parts = tuple(float(p) for p in t.split(","))
            if not all(math.isfinite(p) for p in parts):
                raise ValueError
            return parts
    except ValueError:
        words = {"bool": "true or false", "int": "an integer", "float": "a finite number",
                 "vec": "comma-separated numbers (x,y,z)"}
        raise InputError(f"{key}: expected {words[kind]}{' or none' if optional else ''}, got {text!r}") from None
    return t


def set_setting(scene, key: str, text: str) -> None:
    """Set the setting ``key`` (dotted) of ``scene`` from ``text``, parsed by the field's type.

    Raises :class:`InputError` naming the key for an unknown key, a field that is not a setting,
    or text that does not parse. The value's range is checked by ``scene.validate()``.
    """
    parts = key.split(".")
    obj = scene
    for k, name in enumerate(parts):
        path = ".".join(parts[: k + 1])
        if not (obj is scene or _is_group(obj)):
            raise InputError(f"{'.'.join(parts[:k])}: not a group of settings (the scene script builds it)")
        names = {f.name for f in dataclasses.fields(obj)} | (set(_registered_methods(scene)) if obj is scene else set())
        if name not in names:
            where = ".".join(parts[:k]) or "the scene"
            known = sorted(s.split(".")[k] for s in settings(scene)
                           if s.startswith(".".join(parts[:k]) + "." if k else ""))
            raise InputError(f"{path}: not a setting of {where} (settings: {', '.join(dict.fromkeys(known))})")
        if k < len(parts) - 1:
            obj = getattr(obj, name)
    name = parts[-1]
    if name in NOT_SETTINGS and obj is scene:
        raise InputError(f"{key}: not a setting ({NOT_SETTINGS[name]})")
    value = getattr(obj, name)
    if _is_group(value):
        raise InputError(f"{key}: a group of settings; set one of its fields "
                         f"({', '.join(f.name for f in dataclasses.fields(value))})")
    kind = _scalar_kind(_hints(obj).get(name))
    if kind is None:
        raise InputError(f"{key}: not a setting (the scene script builds it)")
    setattr(obj, name, _parse(key, kind[0], kind[1], text))


def parse_assignment(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` -> (key, value); an argparse type (a malformed one is argparse's one-line error)."""
    import argparse

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (for example pcisph.eta=0.005), got {text!r}")
    return key.strip(), value
