"""Typed schemas of the hand parameter files, and the error messages of every schema.

A hand parameter file (``hand_models/params/*.toml``, the input of
:mod:`hand_models.generate`) and the thumb models file (``params/thumb_models.toml``:
a ``[common]`` hand and ``[models.NAME]`` changes to it) are validated with pydantic
models that forbid unknown keys, check types (a number is a TOML number, not a string or
a boolean), finiteness and physical ranges (lengths, radii and densities > 0, ratios in
(0, 1], ordered joint limits, a radius triple for every digit the hand has, thumb axis
keys that :file:`data/anatomy.toml` defines). Every failure is a :class:`SchemaError`
(a ``ValueError``) whose lines name the file, the key and the value, and for an unknown
key the closest valid one::

    hand parameters my_hand.toml: unknown key 'hand.hand_lenght' (did you mean 'hand.hand_length'?)
    hand parameters my_hand.toml: palm.thickness = -0.028: must be greater than 0

The message machinery (``schema_errors``) and the field types are shared with the
scenario and study schemas of :mod:`dmocc.schema`.

Units as in the files: SI, angles in degrees.
"""

from __future__ import annotations

import difflib
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Name = Annotated[str, Field(strict=True, min_length=1)]
Limits = Annotated[list[Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-180, le=180)]],
                   Field(min_length=2, max_length=2)]  # deg
DIGITS = ("thumb", "index", "middle", "ring", "little")
ANATOMY_FILE = Path(__file__).parent / "data" / "anatomy.toml"


class SchemaError(ValueError):
    """A file that does not fit its schema (one line per problem)."""


def read_toml(path: str | Path, kind: str) -> dict:
    """The content of the TOML file ``path``; a file that is not TOML is a :class:`SchemaError`
    naming the file kind, the file and where the parser stopped."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise SchemaError(f"{kind} {path}: not a TOML file: {err}") from None


class Table(BaseModel):
    """A TOML table: unknown keys are errors, values are read-only."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _ordered(limits: list[float] | None, key: str) -> None:
    if limits is not None and limits[0] >= limits[1]:
        raise ValueError(f"{key} must be [lower, upper] with lower < upper, not {limits!r}")


# ---------------------------------------------------------------------------- hand parameters
class HandTable(Table):
    """``[hand]``: the base, the digits, the size (m) and the tissue density (kg/m^3)."""

    name: Name | None = None
    base: Literal["forearm", "floating", "fixed"]
    digits: Annotated[list[Literal[DIGITS]], Field(min_length=1)]
    hand_length: Positive
    hand_breadth: Positive
    density: Positive

    @model_validator(mode="after")
    def _distinct(self):
        if len(set(self.digits)) != len(self.digits):
            raise ValueError(f"hand.digits lists a digit twice: {self.digits!r}")
        return self


class ForearmTable(Table):
    """``[forearm]`` (a forearm base): the segment (m) and its joint limits (deg)."""

    length: Positive
    radius: Positive
    flexion_limits: Limits
    pronation_limits: Limits

    @model_validator(mode="after")
    def _limits(self):
        _ordered(self.flexion_limits, "forearm.flexion_limits")
        _ordered(self.pronation_limits, "forearm.pronation_limits")
        return self


class PalmTable(Table):
    """``[palm]``: length as a fraction of the hand length, dorso-palmar thickness (m)."""

    length_ratio: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=1)]
    thickness: Positive


Radii = Annotated[list[Positive], Field(min_length=3, max_length=3)]


class DigitRadii(Table):
    """``[digit_radii]``: the three phalanx radii (m) of each digit, proximal first."""

    thumb: Radii | None = None
    index: Radii | None = None
    middle: Radii | None = None
    ring: Radii | None = None
    little: Radii | None = None


class ThumbTable(Table):
    """``[thumb]``: the thumb's neutral orientation (deg) and placement (m)."""

    pronation: Finite
    palmar_pitch: Finite
    radial_yaw: Finite
    cmc_palmar_offset: Finite
    mcp_aa_distal: Annotated[bool, Field(strict=True)]
    cmc_normal_sign: Literal[1.0, -1.0] = 1.0


class _ThumbChange(Table):
    """``thumb = {...}`` of a thumb model: some keys of ``[thumb]``."""

    pronation: Finite | None = None
    palmar_pitch: Finite | None = None
    radial_yaw: Finite | None = None
    cmc_palmar_offset: Finite | None = None
    mcp_aa_distal: Annotated[bool, Field(strict=True)] | None = None
    cmc_normal_sign: Literal[1.0, -1.0] | None = None


def _thumb_axis_keys() -> tuple[str, ...]:
    with open(ANATOMY_FILE, "rb") as f:
        return tuple(tomllib.load(f)["thumb_axes"])


def _thumb_axes_model() -> type[Table]:
    """``[thumb_axes]``: changes to the Hollister axes of ``data/anatomy.toml`` (its keys)."""
    from pydantic import create_model

    fields = {key: (Finite | None, None) for key in _thumb_axis_keys()}
    return create_model("ThumbAxes", __base__=Table, __doc__=_thumb_axes_model.__doc__, **fields)


ThumbAxes = _thumb_axes_model()


class HandParameters(Table):
    """A hand parameter file (``hand_models/params/*.toml``)."""

    hand: HandTable
    forearm: ForearmTable | None = None
    palm: PalmTable
    digit_radii: DigitRadii
    thumb: ThumbTable | None = None
    thumb_axes: ThumbAxes | None = None
    description: str | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if self.hand.base == "forearm" and self.forearm is None:
            raise ValueError("hand.base = 'forearm' needs a [forearm] table (length, radius, flexion_limits, "
                             "pronation_limits)")
        if self.hand.base != "forearm" and self.forearm is not None:
            raise ValueError(f"[forearm] belongs to hand.base = 'forearm', not {self.hand.base!r}")
        missing = [d for d in self.hand.digits if getattr(self.digit_radii, d) is None]
        if missing:
            raise ValueError(f"digit_radii has no radii for {', '.join(missing)} (hand.digits = {self.hand.digits!r})")
        if "thumb" in self.hand.digits and self.thumb is None:
            raise ValueError("a hand with a thumb needs a [thumb] table (pronation, palmar_pitch, radial_yaw, "
                             "cmc_palmar_offset, mcp_aa_distal)")
        return self


class ThumbModel(Table):
    """``[models.NAME]``: a description and changes to ``[common]``'s thumb and axes."""

    description: Name
    thumb: _ThumbChange = _ThumbChange()
    thumb_axes: ThumbAxes = ThumbAxes()


class ThumbModelsFile(Table):
    """The thumb models file (``hand_models/params/thumb_models.toml``)."""

    common: HandParameters  # each model names its hand (thumb_NAME)
    models: Annotated[dict[Name, ThumbModel], Field(min_length=1)]


# ---------------------------------------------------------------------------- hand descriptions
ROLES = ("base", "arm", "wrist", "thumb", "finger")
SURFACE_KINDS = ("cylinder", "sphere", "capsule", "box")


class DigitChain(Table):
    """``[[digits]]``: a digit as its links from the palm outwards (URDF link names)."""

    name: Name
    links: Annotated[list[Name], Field(min_length=1)]


class Surface(Table):
    """``[[surfaces]]``: a contact surface a link offers, the kind of its URDF collision
    primitive (its sizes are the URDF's)."""

    link: Name
    kind: Literal[SURFACE_KINDS]


class JointGroup(Table):
    """``[[groups]]``: joints (URDF names) of one role, with a torque bound (N m; default: each
    joint's URDF ``effort``) that a scenario's ``[torque_bounds]`` may replace, and a passive
    joint damping (N m s/rad; default: each joint's URDF ``<dynamics damping>``)."""

    role: Literal[ROLES]
    joints: Annotated[list[Name], Field(min_length=1)]
    torque_bound: Positive | None = None
    damping: Annotated[float, Field(strict=False, allow_inf_nan=False, ge=0)] | None = None


class Coupling(Table):
    """``[[couplings]]``: ``joint = ratio * follows`` (e.g. DIP = 2/3 PIP)."""

    joint: Name
    follows: Name
    ratio: Finite


class Postures(Table):
    """``[postures]``: joint angles (rad) by joint name; joints not named are at 0 within
    their limits (rest) or at the middle of their range (comfortable, the posture of J4)."""

    rest: dict[Name, Finite] = {}
    comfortable: dict[Name, Finite] = {}


class HandDescriptionFile(Table):
    """A hand description (``<urdf name>.hand.toml`` beside the URDF): what the grasping
    OCP needs to know of a hand beyond its URDF, in the spirit of an SRDF."""

    hand: Name
    urdf: Name
    digits: Annotated[list[DigitChain], Field(min_length=1)]
    surfaces: list[Surface] = []
    groups: Annotated[list[JointGroup], Field(min_length=1)]
    couplings: list[Coupling] = []
    postures: Postures = Postures()

    @model_validator(mode="after")
    def _distinct(self):
        for what, names in (("digits", [d.name for d in self.digits]), ("surfaces", [s.link for s in self.surfaces]),
                            ("groups", [g.role for g in self.groups]),
                            ("group joints", [j for g in self.groups for j in g.joints]),
                            ("coupled joints", [c.joint for c in self.couplings])):
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(f"{what} name {', '.join(repr(n) for n in twice)} more than once")
        return self


# ---------------------------------------------------------------------------- messages
def _model_at(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The schema model that holds the key at ``loc`` (for the valid keys beside it)."""
    keyed = False  # the previous part was a table of named entries: this part is a name
    for part in loc:
        if isinstance(part, int) or keyed:
            keyed = False
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        inner = _first_model(field.annotation)
        if inner is None:
            return None
        keyed = _is_dict(field.annotation)
        model = inner
    return model


def _is_dict(annotation) -> bool:
    if typing.get_origin(annotation) is dict:
        return True
    return typing.get_origin(annotation) is Annotated and _is_dict(typing.get_args(annotation)[0])


def _first_model(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _first_model(arg)
        if found is not None:
            return found
    return None


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not (isinstance(part, str) and (part.startswith(("function-", "literal[", "list[", "constrained-"))
                                              or part in ("int", "float", "str", "bool"))):
            out += f".{part}" if out else str(part)
    return out


def schema_errors(kind: str, source: str, err: ValidationError, schema: type[BaseModel]) -> SchemaError:
    """One :class:`SchemaError` with a line per problem of ``err``, each naming the file kind,
    the file, the key and the value (an unknown key with the closest valid one)."""
    lines, seen = [], set()
    for e in err.errors():
        loc = tuple(e["loc"])
        key = _dotted(loc)
        if e["type"] == "extra_forbidden":
            parent = _model_at(schema, loc[:-1])
            valid = list(parent.model_fields) if parent is not None else []
            close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.6)
            prefix = key[: -len(str(loc[-1]))]
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else (f" (valid keys: {', '.join(valid)})"
                                                                          if valid else "")
            line = f"unknown key '{key}'{hint}"
        elif e["type"] == "missing":
            line = f"missing key '{key}'"
        else:
            message = e["msg"].removeprefix("Value error, ")
            message = message.replace("Input should be", "must be")
            if not key:
                line = message
            elif isinstance(e["input"], dict):  # a rule across a table's keys: the message names them
                line = f"{key}: {message}"
            else:
                line = f"{key} = {e['input']!r}: {message}"
        if line not in seen:  # a union reports each alternative: keep the first line of each kind
            seen.add(line)
            lines.append(f"{kind} {source}: {line}")
    return SchemaError("\n".join(lines))


# ---------------------------------------------------------------------------- entry points
def validate_hand_parameters(raw: dict, source: str) -> HandParameters:
    """A hand parameter file's content, checked (raises :class:`SchemaError`)."""
    try:
        return HandParameters.model_validate(raw)
    except ValidationError as err:
        raise schema_errors("hand parameters", source, err, HandParameters) from None


def validate_thumb_models(raw: dict, source: str) -> ThumbModelsFile:
    """A thumb models file's content, checked (raises :class:`SchemaError`)."""
    try:
        return ThumbModelsFile.model_validate(raw)
    except ValidationError as err:
        raise schema_errors("thumb models", source, err, ThumbModelsFile) from None


# ---------------------------------------------------------------------------- reference
def _type_text(spec: dict, defs: dict) -> str:
    """A JSON-schema property as a short type with its range, e.g. ``number > 0``."""
    if "$ref" in spec:
        return f"table `{spec['$ref'].rsplit('/', 1)[-1]}`"
    if "anyOf" in spec:
        parts = [_type_text(s, defs) for s in spec["anyOf"] if s.get("type") != "null"]
        return " or ".join(parts)
    if "const" in spec:
        return repr(spec["const"])
    if "enum" in spec:
        return " / ".join(repr(v) for v in spec["enum"])
    kind = spec.get("type", "any")
    if kind == "array":
        n = (f"{spec['minItems']}" if spec.get("minItems") == spec.get("maxItems") and "minItems" in spec
             else f"{spec.get('minItems', 0)}+")
        return f"list of {n} ({_type_text(spec.get('items', {}), defs)})"
    if kind == "object":
        inner = spec.get("additionalProperties")
        return f"table of names -> {_type_text(inner, defs)}" if isinstance(inner, dict) else "table"
    bounds = [f"> {spec['exclusiveMinimum']}" if "exclusiveMinimum" in spec else "",
              f">= {spec['minimum']}" if "minimum" in spec else "",
              f"<= {spec['maximum']}" if "maximum" in spec else "",
              f"< {spec['exclusiveMaximum']}" if "exclusiveMaximum" in spec else ""]
    text = {"number": "number", "integer": "whole number", "string": "text", "boolean": "true / false"}.get(kind, kind)
    return " ".join([text] + [b for b in bounds if b])


def reference(models: list[tuple[str, type[BaseModel]]]) -> str:
    """Markdown reference of file schemas: per file kind and table, every key with its type,
    range and default (from the pydantic models, so it cannot drift from the checks)."""
    out = []
    for title, model in models:
        schema = model.model_json_schema()
        defs = schema.get("$defs", {})
        out += [f"## {title}", "", (model.__doc__ or "").strip(), ""]
        tables = [(None, schema)] + sorted(defs.items())
        for name, spec in tables:
            if name is not None:
                out += [f"### `{name}`", "", (spec.get("description") or "").strip(), ""]
            out += ["| key | type | default |", "| --- | --- | --- |"]
            required = set(spec.get("required", []))
            for key, prop in spec.get("properties", {}).items():
                given = prop.get("default")
                default = "required" if key in required else ("-" if given is None or isinstance(given, dict)
                                                              else f"`{given!r}`")
                out.append(f"| `{key}` | {_type_text(prop, defs)} | {default} |")
            out.append("")
    return "\n".join(out).replace("\n\n\n", "\n\n").replace("``", "`")


def validate_hand_description(raw: dict, source: str) -> HandDescriptionFile:
    """A hand description's content, checked (raises :class:`SchemaError`); its links and
    joints are checked against the URDF by :func:`hand_models.description.load_description`."""
    try:
        return HandDescriptionFile.model_validate(raw)
    except ValidationError as err:
        raise schema_errors("hand description", source, err, HandDescriptionFile) from None
