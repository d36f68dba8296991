"""What pythonfmu 0.7 leaves out of modelDescription.xml, patched into the XML it writes:

- a unit on every Real and the `UnitDefinitions` those units need (SI base-unit exponents);
- `ModelStructure`: `dependencies` on every output (the real direct-feedthrough lists; empty
  for states) and `InitialUnknowns` with their dependencies, so that `fmpy validate` passes;
- start values written with repr (pythonfmu writes %.16g, which does not round-trip a
  double: pi/2 came back 4e-16 off).
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence
from xml.etree.ElementTree import Element, SubElement

# name -> exponents of SI base units (FMI 2.0 BaseUnit attributes)
UNIT_DEFINITIONS: Dict[str, Dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m": {"kg": 1, "m": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
}


def patch(root: Element, variables: Sequence, units: Dict[str, str], start_values: Dict[str, float],
          output_deps: Dict[str, List[str]], initial_deps: Dict[str, Optional[List[str]]],
          parameters: Sequence[str]) -> Element:
    """Patch pythonfmu's model description `root` in place (see the module docstring).

    variables: the registered variables in value-reference order; units: name -> unit of each
    Real; start_values: exact start values by name; output_deps: output -> inputs it depends
    on directly; initial_deps: output -> the knowns it depends on at initialization (None: its
    inputs and every parameter)."""
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    # UnitDefinitions go right after CoSimulation (FMI 2.0 schema order).
    unit_defs = Element("UnitDefinitions")
    for name in sorted(set(units.values())):
        unit = SubElement(unit_defs, "Unit", {"name": name})
        if UNIT_DEFINITIONS[name]:
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[name].items()})
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, unit_defs)
    for sv in root.find("ModelVariables"):
        real = sv.find("Real")
        if real is not None:
            name = sv.get("name")
            real.set("unit", units[name])
            if real.get("start") is not None:
                real.set("start", repr(float(start_values[name])))
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = SubElement(structure, "Outputs")
    initial = SubElement(structure, "InitialUnknowns")
    for name, deps in output_deps.items():
        SubElement(outputs, "Unknown", {"index": str(index[name]),
                                        "dependencies": " ".join(str(index[d]) for d in deps)})
    for name in output_deps:                     # InitialUnknowns are listed in index order
        deps = initial_deps[name]
        if deps is None:
            deps = list(output_deps[name]) + list(parameters)
        SubElement(initial, "Unknown", {"index": str(index[name]),
                                        "dependencies": " ".join(str(index[d]) for d in sorted(deps, key=index.get))})
    return root
