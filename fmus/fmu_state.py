"""Saved FMU states as plain data: a fixed binary layout that cannot run code.

fmi2SerializeFMUstate writes, and fmi2DeSerializeFMUstate reads, this layout (little-endian;
version 1) and nothing else; decoding builds numbers, strings and numpy arrays only, never an
object named by the bytes (pickle did, and a crafted state ran a shell command in the host):

    magic        8 bytes   b"SRFMUST\\0"
    version      u16       1
    model        u16 length + UTF-8: the model identifier (SpaceRobotPlant, ...)
    digest       32 bytes  SHA-256 of the FMU's interface: its variables (value reference, name,
                           type, causality, variability) and the state's field layout (names,
                           types, scalar or array); `interface_digest`
    field count  u32
    each field   name (u16 length + UTF-8), type code u8, ndim u8, ndim x u32 dimensions, data:
                   float64, int64: 8 bytes per element; bool: 1 byte per element, 0 or 1;
                   str: scalar only, u32 length + UTF-8; none: scalar only, no data
    nothing after the last field

`decode` checks the layout (every length against the bytes that remain, before anything is
allocated) and returns an `FmuState`; whether its fields fit an instance (model identifier,
digest, every field present with its type, shape and finiteness) is `validate`'s job, called by
fmi2SetFMUstate before anything of the instance changes (fmus/base.py).
"""
from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, Optional, Tuple

import numpy as np

MAGIC = b"SRFMUST\x00"
VERSION = 1
DIGEST_SIZE = 32
MAX_FIELDS = 4096
MAX_NDIM = 4
MAX_NAME = 256

# type code -> (name, numpy dtype or None for scalars only)
CODES = {1: ("float64", np.dtype("<f8")), 2: ("int64", np.dtype("<i8")), 3: ("bool", np.dtype("u1")),
         4: ("str", None), 5: ("none", None)}
CODE_OF = {name: code for code, (name, _) in CODES.items()}


class StateError(ValueError):
    """A saved state that is refused: not readable, or not a state of this instance."""


class FmuState:
    """An FMU state in memory (what fmi2GetFMUstate returns, fmi2DeSerializeFMUstate builds and
    fmi2SetFMUstate restores): the model identifier, the interface digest, and the fields (name
    -> float, int, bool, str, None or a numpy float64/int64/bool array). `error` is the reason
    when it came from bytes that are not a state (pythonfmu calls the deserializer on the class,
    where an exception could not be made memory-safe: fmi2SetFMUstate refuses it instead).

    Each FMU carries its own copy of this module, so states of other models are instances of
    other classes: `validate` reads the attributes, never isinstance."""

    __slots__ = ("model_identifier", "digest", "fields", "error")

    def __init__(self, model_identifier: str, digest: bytes, fields: Dict[str, object],
                 error: Optional[str] = None):
        self.model_identifier = model_identifier
        self.digest = digest
        self.fields = fields
        self.error = error

    @classmethod
    def invalid(cls, reason: str) -> "FmuState":
        return cls("", b"", {}, reason)

    def __repr__(self):
        return (f"FmuState({self.model_identifier!r}, {len(self.fields)} fields"
                + (f", error={self.error!r})" if self.error else ")"))


@dataclass(frozen=True)
class Field:
    """What a state field must be: its type codes (scalar: one of them; array: the first), the
    required shape (None: a scalar; else a function of the candidate's fields giving the shape,
    for arrays whose size follows a parameter), finite values (numeric state)."""

    types: Tuple[str, ...]
    shape: Optional[Callable[[Dict[str, object]], tuple]] = None
    finite: bool = True

    def layout(self) -> str:
        return f"{'|'.join(self.types)}{'[]' if self.shape else ''}"


def fixed_shape(shape: tuple) -> Callable[[Dict[str, object]], tuple]:
    return lambda fields, s=tuple(shape): s


def interface_digest(model_identifier: str, variables: Iterable[tuple], spec: Dict[str, Field]) -> bytes:
    """SHA-256 of the model identifier, the variables (tuples of strings or numbers) and the
    state's field layout."""
    h = hashlib.sha256(b"spacerobot-fmu-state/1\n")
    h.update(model_identifier.encode() + b"\n")
    for var in variables:
        h.update(("\t".join(map(str, var)) + "\n").encode())
    for name, field in spec.items():
        h.update(f"{name}\t{field.layout()}\n".encode())
    return h.digest()


# ----------------------------------------------------------------------------- encode
def _scalar_code(value) -> int:
    if value is None:
        return CODE_OF["none"]
    if isinstance(value, (bool, np.bool_)):
        return CODE_OF["bool"]
    if isinstance(value, (int, np.integer)):
        return CODE_OF["int64"]
    if isinstance(value, (float, np.floating)):
        return CODE_OF["float64"]
    if isinstance(value, str):
        return CODE_OF["str"]
    raise TypeError(f"a {type(value).__name__}")


def _name(text: str, what: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > MAX_NAME:
        raise ValueError(f"{what} longer than {MAX_NAME} bytes")
    return struct.pack("<H", len(raw)) + raw


def encode(state: FmuState) -> bytes:
    """The bytes of `state` (raises TypeError/ValueError naming a field that has no encoding)."""
    parts = [MAGIC, struct.pack("<H", VERSION), _name(state.model_identifier, "model identifier")]
    if len(state.digest) != DIGEST_SIZE:
        raise ValueError(f"digest of {len(state.digest)} bytes")
    parts += [state.digest, struct.pack("<I", len(state.fields))]
    for name, value in state.fields.items():
        parts.append(_name(name, f"field name {name!r}"))
        if isinstance(value, np.ndarray):
            kind = {"f": "float64", "i": "int64", "b": "bool"}.get(value.dtype.kind)
            if kind is None or value.ndim > MAX_NDIM or value.ndim == 0:
                raise TypeError(f"field {name}: an array of {value.dtype} with {value.ndim} dimensions")
            code = CODE_OF[kind]
            parts.append(struct.pack(f"<BB{value.ndim}I", code, value.ndim, *value.shape))
            parts.append(np.ascontiguousarray(value, dtype=CODES[code][1]).tobytes())
            continue
        try:
            code = _scalar_code(value)
        except TypeError as exc:
            raise TypeError(f"field {name}: {exc}") from None
        parts.append(struct.pack("<BB", code, 0))
        if code == CODE_OF["float64"]:
            parts.append(struct.pack("<d", float(value)))
        elif code == CODE_OF["int64"]:
            parts.append(struct.pack("<q", int(value)))      # (struct.error beyond int64: a ValueError)
        elif code == CODE_OF["bool"]:
            parts.append(b"\x01" if value else b"\x00")
        elif code == CODE_OF["str"]:
            raw = value.encode("utf-8")
            parts.append(struct.pack("<I", len(raw)) + raw)
    return b"".join(parts)


# ----------------------------------------------------------------------------- decode
class _Reader:
    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0

    def take(self, n: int, what: str) -> bytes:
        if n > len(self.data) - self.pos:
            raise StateError(f"truncated: {what} needs {n} bytes at byte {self.pos}, "
                             f"{len(self.data) - self.pos} left (of {len(self.data)})")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, fmt: str, what: str):
        return struct.unpack(fmt, self.take(struct.calcsize(fmt), what))

    def text(self, size_fmt: str, what: str) -> str:
        (n,) = self.unpack(size_fmt, f"{what} length")
        raw = self.take(n, what)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise StateError(f"{what} at byte {self.pos - n} is not UTF-8") from None


def decode(data: bytes) -> FmuState:
    """The FmuState in `data`; StateError naming what is wrong (and where) otherwise."""
    data = bytes(data)
    r = _Reader(data)
    if data[:len(MAGIC)] != MAGIC:
        raise StateError(f"not a serialized FMU state of these FMUs (the first bytes {data[:8]!r} are not "
                         f"the magic {MAGIC!r}; {len(data)} bytes)")
    r.take(len(MAGIC), "the magic")
    (version,) = r.unpack("<H", "the format version")
    if version != VERSION:
        raise StateError(f"state format version {version}; this FMU reads version {VERSION}")
    model = r.text("<H", "the model identifier")
    digest = r.take(DIGEST_SIZE, "the interface digest")
    (count,) = r.unpack("<I", "the field count")
    if count > MAX_FIELDS:
        raise StateError(f"{count} fields (at most {MAX_FIELDS})")
    fields: Dict[str, object] = {}
    name = None
    for k in range(count):
        name = r.text("<H", f"the name of field {k}" + (f" (after field {name})" if name else ""))
        if name in fields:
            raise StateError(f"field {name}: given twice")
        code, ndim = r.unpack("<BB", f"field {name}: type and ndim")
        if code not in CODES:
            raise StateError(f"field {name}: unknown type code {code}")
        kind, dtype = CODES[code]
        if ndim > MAX_NDIM or (ndim and dtype is None):
            raise StateError(f"field {name}: {ndim} dimensions for type {kind}")
        if ndim:
            shape = r.unpack(f"<{ndim}I", f"field {name}: shape")
            size = math.prod(shape)
            raw = r.take(size * dtype.itemsize, f"field {name}: data of shape {shape}")
            array = np.frombuffer(raw, dtype=dtype).reshape(shape)
            if kind == "bool":
                if array.size and array.max() > 1:
                    raise StateError(f"field {name}: a bool array holds a byte other than 0 or 1")
                array = array.astype(bool)
            fields[name] = np.array(array, dtype=array.dtype.newbyteorder("="))    # own, writable, native
            continue
        if kind == "float64":
            (fields[name],) = r.unpack("<d", f"field {name}: value")
        elif kind == "int64":
            (fields[name],) = r.unpack("<q", f"field {name}: value")
        elif kind == "bool":
            (b,) = r.unpack("<B", f"field {name}: value")
            if b > 1:
                raise StateError(f"field {name}: bool byte {b}, not 0 or 1")
            fields[name] = bool(b)
        elif kind == "str":
            fields[name] = r.text("<I", f"field {name}: text")
        else:
            fields[name] = None
    if r.pos != len(data):
        raise StateError(f"{len(data) - r.pos} bytes after the last field (byte {r.pos} of {len(data)})")
    return FmuState(model, digest, fields)


# ----------------------------------------------------------------------------- validate
def type_name(value) -> str:
    if isinstance(value, np.ndarray):
        return f"{value.dtype} array of shape {value.shape}"
    try:
        return CODES[_scalar_code(value)][0]
    except TypeError:
        return type(value).__name__


def validate(state, model_identifier: str, digest: bytes, spec: Dict[str, Field]) -> Dict[str, object]:
    """The fields of `state` if it is a state of this model and interface whose every field
    matches `spec` (present, type, shape, finite); else StateError naming the first field (or
    the model, the digest) that does not. Reads only; changes nothing."""
    if type(state).__name__ != "FmuState" or not all(hasattr(state, a) for a in FmuState.__slots__):
        raise StateError(f"not an FMU state of {model_identifier} (a {type(state).__name__})")
    if state.error:
        raise StateError(state.error)
    if state.model_identifier != model_identifier:
        raise StateError(f"a state of {state.model_identifier!r}, not of {model_identifier!r}")
    if state.digest != digest:
        raise StateError(f"a state of {model_identifier} with another interface (digest "
                         f"{bytes(state.digest).hex()[:12]}, this FMU's {digest.hex()[:12]}): saved by another "
                         "version of this FMU")
    fields = state.fields
    if not isinstance(fields, dict):
        raise StateError(f"fields are a {type(fields).__name__}")
    for name in fields:
        if name not in spec:
            raise StateError(f"field {name}: not a field of a {model_identifier} state")
    for name, field in spec.items():         # scalars first: array shapes may follow them
        if name not in fields:
            raise StateError(f"field {name}: missing")
        if field.shape is None:
            _check_scalar(name, fields[name], field)
    for name, field in spec.items():
        if field.shape is not None:
            _check_array(name, fields[name], field, field.shape(fields))
    return fields


def _check_scalar(name, value, field):
    if isinstance(value, np.ndarray):
        raise StateError(f"field {name}: {type_name(value)}, expected a {' or '.join(field.types)} scalar")
    kind = type_name(value)
    if kind not in field.types:
        raise StateError(f"field {name}: {kind} {value!r}, expected {' or '.join(field.types)}")
    if field.finite and kind == "float64" and not math.isfinite(value):
        raise StateError(f"field {name}: {value!r}, must be finite")


def _check_array(name, value, field, shape):
    want = CODES[CODE_OF[field.types[0]]][1]
    if not isinstance(value, np.ndarray):
        raise StateError(f"field {name}: {type_name(value)}, expected a {field.types[0]} array of shape {shape}")
    if value.dtype.kind != want.kind or value.dtype.itemsize != want.itemsize:
        raise StateError(f"field {name}: {value.dtype} array, expected {field.types[0]}")
    if value.shape != tuple(shape):
        raise StateError(f"field {name}: shape {value.shape}, expected {tuple(shape)}")
    if field.finite and value.dtype.kind == "f" and not np.isfinite(value).all():
        bad = int(np.argmax(~np.isfinite(value.ravel())))
        raise StateError(f"field {name}: entry {bad} = {float(value.ravel()[bad])!r}, must be finite")


def CURRENT(fields):
    """Shape placeholder of `ARRAY`: the instance's array as it is (resolved by fmus/base.py)."""
    raise AssertionError("CURRENT is resolved by the FMU instance")


ARRAY = Field(("float64",), CURRENT)          # a float64 state array of fixed shape, finite
FLOAT = Field(("float64",))
INT = Field(("int64",))
BOOL = Field(("bool",))
