"""Plant parameters (Table 1 by default) and the state layout of docs/conventions.md."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Tuple

from . import table1
from .fmu_parameters import FmuParameter, ParameterError, ParameterTable, check_finite

__all__ = ["MAGNITUDE_LIMIT", "ParameterError", "PlantParameters", "StateLayout", "plant_table"]

# Every physical parameter (SI units) is at most this large and, where it must be > 0, at least
# its inverse: a value outside is refused naming the FMU parameter. Table 1's values lie between
# 1 and 500; the model raises them to high powers (the mode shapes' integrals over a link, EI /
# l^3), and beyond the range its matrices overflow (l1 = 1e300: overflow in the mode shapes'
# Gram matrix, RuntimeWarnings, then "array must not contain infs or NaNs"; l1 = 1e100: NaN).
# This bounds overflow only: inside the range an extreme value can still leave no usable model
# (l1 = 1e9: the mass matrix is numerically singular, a LinAlgError at initialization; k_chi =
# 1e12: a top frequency beyond the substep limit, plant/setup.py MAX_SUBSTEP_RATE).
MAGNITUDE_LIMIT = 1e12


def _as_tuple(value, name: str, length: int, cast=float) -> tuple:
    if isinstance(value, (int, float)):
        value = (value,) * length
    try:
        value = tuple(cast(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, value, f"expected {length} numbers") from exc
    if len(value) != length:
        raise ParameterError(name, value, f"expected {length} values (one per link), got {len(value)}")
    return value


@dataclass(frozen=True)
class PlantParameters:
    """Physical parameters of the planar space robot (Eqs. 1-8).

    Defaults are the paper's Table 1 (two links, two modes each). Per-link fields are tuples of
    length n = len(lengths); a scalar given for a per-link field is broadcast. Validated on
    construction: every error names the offending field and value.

    Hubs (optional, default zero as in the paper): a hub at joint O_i has mass hub_mass[i-1]
    at O_i and inertia hub_inertia[i-1] rotating with theta_i.
    Modal damping (optional, default zero): ratio zeta per flexible coordinate
    [xi_1_1 .. xi_n_kn, chi]; the damping force on coordinate j is 2 zeta_j sqrt(K_jj M0_jj)
    delta_j', M0_jj the diagonal of the mass matrix at the zero state.
    """

    l0: float = table1.L0
    lengths: Tuple[float, ...] = table1.LINK_LENGTHS
    m0: float = table1.M0
    J0: float = table1.J0
    rho: Tuple[float, ...] = table1.RHO
    EI: Tuple[float, ...] = table1.EI
    k_chi: float = table1.K_CHI
    modes: Tuple[int, ...] = table1.MODES
    hub_mass: Tuple[float, ...] = None
    hub_inertia: Tuple[float, ...] = None
    modal_damping: Tuple[float, ...] = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)
        try:
            lengths = tuple(float(v) for v in (self.lengths if not isinstance(self.lengths, (int, float)) else (self.lengths,)))
        except (TypeError, ValueError) as exc:
            raise ParameterError("lengths", self.lengths, "expected numbers") from exc
        n = len(lengths)
        if n < 1:
            raise ParameterError("lengths", self.lengths, "need at least one link")
        set_("lengths", lengths)
        set_("rho", _as_tuple(self.rho, "rho", n))
        set_("EI", _as_tuple(self.EI, "EI", n))
        modes = _as_tuple(self.modes, "modes", n, cast=lambda v: v)
        for i, k in enumerate(modes):
            if isinstance(k, bool) or not float(k).is_integer() or k < 0:
                raise ParameterError("modes", k, "must be an integer >= 0", index=i)
        set_("modes", tuple(int(k) for k in modes))
        set_("hub_mass", _as_tuple(0.0 if self.hub_mass is None else self.hub_mass, "hub_mass", n))
        set_("hub_inertia", _as_tuple(0.0 if self.hub_inertia is None else self.hub_inertia, "hub_inertia", n))
        n_flex = sum(self.modes) + 1
        set_("modal_damping", _as_tuple(0.0 if self.modal_damping is None else self.modal_damping,
                                        "modal_damping", n_flex))
        for name in ("l0", "m0", "J0", "k_chi"):
            set_(name, float(getattr(self, name)))
        for f in fields(self):
            check_finite(f.name, getattr(self, f.name))
        for name in ("l0", "m0", "J0", "k_chi"):
            if getattr(self, name) <= 0:
                raise ParameterError(name, getattr(self, name), "must be > 0")
        for name in ("lengths", "rho", "EI"):
            for i, v in enumerate(getattr(self, name)):
                if v <= 0:
                    raise ParameterError(name, v, "must be > 0", index=i)
        for name in ("hub_mass", "hub_inertia", "modal_damping"):
            for i, v in enumerate(getattr(self, name)):
                if v < 0:
                    raise ParameterError(name, v, "must be >= 0", index=i)
        big, small = MAGNITUDE_LIMIT, 1.0 / MAGNITUDE_LIMIT
        for name in ("l0", "m0", "J0", "k_chi", "lengths", "rho", "EI", "hub_mass", "hub_inertia", "modal_damping"):
            value = getattr(self, name)
            for i, v in enumerate(value if isinstance(value, tuple) else (value,)):
                index = i if isinstance(value, tuple) else None
                if v > big:
                    raise ParameterError(name, v, f"must be at most {big:g} (plant/parameters.py MAGNITUDE_LIMIT: "
                                                  f"beyond, the model's matrices overflow)", index=index)
                if 0 < v < small and name not in ("hub_mass", "hub_inertia", "modal_damping"):
                    raise ParameterError(name, v, f"must be at least {small:g} (plant/parameters.py "
                                                  f"MAGNITUDE_LIMIT: below, the model's matrices overflow)",
                                         index=index)

    @classmethod
    def for_structure(cls, modes, **overrides) -> "PlantParameters":
        """Defaults for any number of links: link i takes Table 1's values of link min(i, 2)
        (the paper has two links), with modes[i] modes."""
        n = len(modes)
        pick = lambda values: tuple(values[min(i, len(values) - 1)] for i in range(n))
        kwargs = dict(lengths=pick(table1.LINK_LENGTHS), rho=pick(table1.RHO), EI=pick(table1.EI),
                      modes=tuple(modes))
        kwargs.update(overrides)
        return cls(**kwargs)

    @classmethod
    def from_fmu_parameters(cls, fields: dict, modes) -> "PlantParameters":
        """The plant from `plant_table(modes).fields(values)` (or its "plant" part)."""
        return cls(modes=tuple(modes), **fields)

    @classmethod
    def nested_in(cls, fields: dict, modes) -> tuple:
        """(the PlantParameters of `fields["plant"]`, the other fields): for a controller whose
        parameter table carries the plant's parameters under "plant." (its errors then name
        plant.<field>, which the table maps to the FMU parameter)."""
        rest = dict(fields)
        try:
            return cls.from_fmu_parameters(rest.pop("plant"), modes), rest
        except ParameterError as exc:
            raise exc.within("plant") from None

    @property
    def n_links(self) -> int:
        return len(self.lengths)

    @property
    def total_mass(self) -> float:
        return self.m0 + sum(r * l for r, l in zip(self.rho, self.lengths)) + sum(self.hub_mass)


@dataclass(frozen=True)
class StateLayout:
    """Coordinate order of docs/conventions.md: x = [q0..qn, xi_1_1..xi_n_kn, chi].

    The full state is [x, x'] (length 2 N). Slices are into x.
    """

    modes: Tuple[int, ...]
    n_q: int = field(init=False)
    n_xi: int = field(init=False)
    n: int = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "n_q", len(self.modes) + 1)
        object.__setattr__(self, "n_xi", sum(self.modes))
        object.__setattr__(self, "n", self.n_q + self.n_xi + 1)

    @property
    def q(self) -> slice:
        return slice(0, self.n_q)

    @property
    def xi(self) -> slice:
        return slice(self.n_q, self.n_q + self.n_xi)

    @property
    def chi(self) -> int:
        return self.n - 1

    @property
    def delta(self) -> slice:
        """Fast coordinates delta = [xi; chi] (Eq. 9)."""
        return slice(self.n_q, self.n)

    def xi_of_link(self, i: int) -> slice:
        """Modal coordinates of link i (1-based, as in the paper)."""
        start = self.n_q + sum(self.modes[: i - 1])
        return slice(start, start + self.modes[i - 1])

    def names(self):
        """Coordinate names, as the FMU interface spells them."""
        names = [f"q{i}" for i in range(self.n_q)]
        for i, k in enumerate(self.modes, start=1):
            names += [f"xi{i}_{j}" for j in range(1, k + 1)]
        return names + ["chi"]


def plant_table(modes, prefix: str = "", of: str = "", damping: bool = True) -> ParameterTable:
    """The plant's physical parameters as FMU parameters (Table 1 defaults, for `modes` per
    link): l0 m0 J0 k_chi, per link l_i rho_i EI_i hub_mass_i hub_inertia_i, and the modal
    damping ratio zeta_<coordinate> of every flexible coordinate (`damping`). `prefix` nests
    the fields ("plant." inside a controller's parameters); `of` completes the descriptions
    ("of the controlled plant (the controller's model of it)")."""
    d = PlantParameters.for_structure(modes)
    lay = StateLayout(d.modes)
    f = lambda name: prefix + name
    rows = [FmuParameter("l0", f("l0"), None, "m", f"Distance O0-O1, base centre to joint 1, at chi = 0{of}", d.l0),
            FmuParameter("m0", f("m0"), None, "kg", f"Base mass{of}", d.m0),
            FmuParameter("J0", f("J0"), None, "kg.m2", f"Base moment of inertia about its centre of mass{of}", d.J0),
            FmuParameter("k_chi", f("k_chi"), None, "N/m", f"Base spring stiffness{of}", d.k_chi)]
    for i in range(1, d.n_links + 1):
        k = i - 1
        rows += [FmuParameter(f"l{i}", f("lengths"), k, "m", f"Length of link {i}{of}", d.lengths[k]),
                 FmuParameter(f"rho{i}", f("rho"), k, "kg/m", f"Linear density of link {i}{of}", d.rho[k]),
                 FmuParameter(f"EI{i}", f("EI"), k, "N.m2", f"Bending stiffness of link {i}{of}", d.EI[k]),
                 FmuParameter(f"hub_mass{i}", f("hub_mass"), k, "kg", f"Hub mass at joint {i} (0 in the paper){of}",
                              d.hub_mass[k]),
                 FmuParameter(f"hub_inertia{i}", f("hub_inertia"), k, "kg.m2",
                              f"Hub inertia at joint {i}, rotating with link {i} (0 in the paper){of}", d.hub_inertia[k])]
    if damping:
        for j, name in enumerate(lay.names()[lay.n_q:]):
            rows.append(FmuParameter(f"zeta_{name}", f("modal_damping"), j, "1",
                                     f"Modal damping ratio of {name} (0 in the paper){of}", d.modal_damping[j]))
    return ParameterTable(rows)
