"""TOML configs -> validated :class:`~timesim.config.specs.Config`.

``load_config(path, overrides=["model.N=200", ...])`` reads a file, applies
``section.key=value`` overrides (values parsed as TOML, else taken as strings),
rejects unknown sections and keys by name, and builds the frozen dataclasses.
``Config.text`` holds the effective configuration as TOML, so a result file
carries exactly what produced it.
"""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from timesim.config.neely_kim import NeelyKimParams
from timesim.config.specs import (ActivitySpec, AdaptationSpec, CheckpointSpec, Config,
                                  InputSpec, KernelSpec, ModelParams, NoiseSpec, OutputSpec,
                                  SimulationSpec, StiffnessSpec, TuningSpec)

SECTIONS = {
    "model": ModelParams,
    "kernel": KernelSpec,
    "activity": ActivitySpec,
    "stiffness": StiffnessSpec,
    "noise": NoiseSpec,
    "tuning": TuningSpec,
    "simulation": SimulationSpec,
    "input": InputSpec,
    "adaptation": AdaptationSpec,
    "checkpoint": CheckpointSpec,
    "output": OutputSpec,
}

# [model] family -> the dataclass of its [model] section
MODEL_PARAMS = {"box": ModelParams, "neely_kim": NeelyKimParams}


def parse_value(text: str):
    """The TOML value of ``text`` (``--set`` right-hand side); the text itself if it is
    not valid TOML (so bare words need no quotes)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(data: dict, assignment: str) -> None:
    """Apply one ``section.key[.sub]=value`` assignment to the raw config dict."""
    if "=" not in assignment:
        raise ValueError(f"--set {assignment!r}: expected section.key=value")
    path, value = assignment.split("=", 1)
    keys = [k.strip() for k in path.strip().split(".")]
    if len(keys) < 2 or not all(keys):
        raise ValueError(f"--set {assignment!r}: expected section.key=value")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ValueError(f"--set {assignment!r}: {k!r} is not a table")
    node[keys[-1]] = parse_value(value.strip())


def _build(cls, table: dict, where: str):
    if not isinstance(table, dict):
        raise ValueError(f"[{where}]: must be a table, got {table!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ValueError(f"[{where}] unknown key {unknown[0]!r}; allowed keys: "
                         f"{', '.join(sorted(names))}")
    kw = dict(table)
    if cls is KernelSpec:
        for sub in ("base", "apex"):
            if isinstance(kw.get(sub), dict):
                kw[sub] = _build(KernelSpec, kw[sub], f"{where}.{sub}")
    for k, v in kw.items():
        if isinstance(v, list):
            kw[k] = tuple(v)
        if cls is ModelParams and isinstance(v, int) and k != "N":
            kw[k] = float(v)
    return cls(**kw)


def config_from_dict(data: dict) -> Config:
    """Validated Config from a raw dict (as read from TOML)."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(f"unknown config section [{unknown[0]}]; allowed sections: "
                         f"{', '.join(sorted(SECTIONS))}")
    sections = dict(SECTIONS)
    model = data.get("model", {})
    family = model.get("family", "box") if isinstance(model, dict) else "box"
    params = MODEL_PARAMS.get(family, ModelParams)  # an unknown family fails in ModelParams
    sections["model"] = params
    unused = sorted(set(params.unused_sections) & set(data))
    if unused:
        raise ValueError(f"[{unused[0]}]: not used by [model] family = {family!r} "
                         f"({params.unused_reason}); remove the section")
    built = {name: _build(cls, data.get(name, {}), name) for name, cls in sections.items()}
    return Config(**built, text=dump_toml(data))


def load_config(path: str | Path | None = None, overrides=(), text: str | None = None) -> Config:
    """Read a TOML file (or ``text``), apply ``overrides``, validate."""
    if text is None:
        text = Path(path).read_text() if path is not None else ""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path or 'config'}: invalid TOML: {e}") from None
    for a in overrides:
        apply_override(data, a)
    return config_from_dict(data)


def toml_value(v) -> str:
    """``v`` (bool, number, string, list/tuple, dict) as TOML text."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(e)}" for k, e in v.items()) + "}"
    raise ValueError(f"cannot write {v!r} as TOML")


def dump_toml(data: dict) -> str:
    """TOML text for a dict of sections (tables of scalars, lists, inline tables)."""
    out = []
    for section, table in data.items():
        out.append(f"[{section}]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in table.items())
        out.append("")
    return "\n".join(out)
