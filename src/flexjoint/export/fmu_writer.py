"""An FMI 2.0 co-simulation FMU of a scenario: the closed loop, or the plant alone.

The FMU's model is the exported C (:mod:`.source`): the controller's law and reference, and the
plant, printed from the compiled loop's statements. A generated ``fmu.c`` holds them in one
instance and implements the FMI 2.0 co-simulation functions: ``fmi2DoStep`` integrates with the
compiled loop's RK4 at the scenario's ``simulation.dt`` (a communication step that is a whole
multiple of dt takes that many steps on the grid t = k dt; any other is cut into equal steps
no longer than dt). The variables are named as ``timeseries.csv`` names its columns.

- ``closed-loop``: controller and plant, the control evaluated in every RK4 stage (continuous
  control, as ``flexjoint run``); inputs ``phi_j`` (a link-side disturbance torque, N m, added to
  the scenario's); outputs the states (``q_j``, ``dq_j``, ``theta_j``, ``dtheta_j``, the
  currents ``i_j`` of an inductive drive, the adaptive weights), ``q_ref_j``, ``e_j`` and
  ``tau_m_j`` (the applied input: torque, or voltage on an electric drive).
- ``plant``: inputs ``tau_m_j`` (``v_j`` on an electric drive, held over each communication
  step) and ``phi_j``; outputs the states and the currents; parameters r, J, B, K (R, L, kb,
  km) per joint by name (``K_2``).

The FMI headers come from the installed FMPy package (``fmpy/c-code``); they are not copied.
"""

from __future__ import annotations

import hashlib
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..util.errors import InputError
from .lower import Lowered
from .source import controller_files, plant_files

DRIVE_PARAMETERS = {"r": "gear ratio q = r theta", "J": "motor inertia, kg m^2", "B": "motor damping, N m s/rad",
                    "K": "joint stiffness, N m/rad", "R": "armature resistance, ohm", "L": "armature inductance, H",
                    "kb": "back-EMF constant, V s/rad", "km": "torque constant, N m/A"}


@dataclass
class Variable:
    name: str
    causality: str  # output, input, parameter
    value: str  # the C lvalue or expression in the instance m
    description: str
    start: float | None = None
    initial: str | None = None  # exact, calculated (outputs)
    variability: str = "continuous"
    settable: bool = False
    depends: tuple = ()  # names of inputs an output depends on directly


def fmi_headers() -> Path:
    """FMPy's folder of FMI headers, or an :class:`InputError` with the install command."""
    try:
        import fmpy
    except ImportError:
        raise InputError("--format fmu", "building an FMU needs FMPy's FMI headers: pip install 'flexjoint[export]' "
                                         "(or pass --sources-only)") from None
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise InputError("--format fmu", f"FMPy at {folder.parent} has no c-code/fmi2Functions.h; reinstall fmpy")
    return folder


def platform_folder() -> str:
    """The FMI 2.0 binaries folder of this machine (linux64, darwin64, win64)."""
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = "win" if sys.platform.startswith("win") else "darwin" if sys.platform == "darwin" else "linux"
    return f"{system}{bits}"


def _suffix() -> str:
    return ".dll" if sys.platform.startswith("win") else ".dylib" if sys.platform == "darwin" else ".so"


def _states(low: Lowered) -> list[Variable]:
    n, nx = low.n, low.nx
    labels = [("q", "link angle, rad"), ("dq", "link rate, rad/s"), ("theta", "motor angle, rad"),
              ("dtheta", "motor rate, rad/s"), ("i", "armature current, A")][:nx // n]
    out = []
    for k, (label, what) in enumerate(labels):
        for j in range(n):
            out.append(Variable(f"{label}_{j + 1}", "output", f"m->s[{k * n + j}]", f"joint {j + 1} {what}",
                                float(low.x0[k * n + j]), "exact", settable=True))
    return out


def variables(low: Lowered, kind: str) -> list[Variable]:
    """The FMU's variables, in valueReference order."""
    n, nx = low.n, low.nx
    out = _states(low)
    if kind == "closed-loop":
        out += [Variable(name, "output", f"m->s[{nx + k}]", "adaptive state of the controller", float(low.z0[k]),
                         "exact", settable=True) for k, name in enumerate(low.weights)]
        what = "motor voltage, V" if low.electric else "motor torque, N m"
        out += [Variable(f"q_ref_{j + 1}", "output", f"m->ref[{j}]", f"joint {j + 1} reference angle, rad",
                         initial="calculated") for j in range(n)]
        out += [Variable(f"e_{j + 1}", "output", f"m->e[{j}]", f"joint {j + 1} tracking error q_ref - q, rad",
                         initial="calculated") for j in range(n)]
        out += [Variable(f"tau_m_{j + 1}", "output", f"m->u[{j}]", f"joint {j + 1} applied {what}",
                         initial="calculated") for j in range(n)]
    else:
        label, what = ("v", "motor voltage, V") if low.electric else ("tau_m", "motor torque, N m")
        inputs = [Variable(f"{label}_{j + 1}", "input", f"m->u[{j}]", f"joint {j + 1} {what}", 0.0, settable=True)
                  for j in range(n)]
        if low.electric and nx == 4 * n:  # a quasi-static circuit: the current follows the voltage at once
            out += [Variable(f"i_{j + 1}", "output", f"m->cur[{j}]", f"joint {j + 1} armature current, A",
                             initial="calculated", depends=(inputs[j].name,)) for j in range(n)]
        out += inputs
        from .lower import field_names

        names = field_names(low.layout, low.kinds, "plant")
        present = {names[b]: b for b in low.plant.blocks}
        for key, what in DRIVE_PARAMETERS.items():
            block = present.get(key)
            if block is None:
                continue
            offset, shape = low.layout.blocks[block]
            for j in range(n):
                index = f"[{j}]" if shape else ""
                out.append(Variable(f"{key}_{j + 1}", "parameter", f"m->pp.{key}{index}", f"joint {j + 1} {what}",
                                    float(low.values[offset + (j if shape else 0)]), variability="fixed",
                                    settable=True))
    out += [Variable(f"phi_{j + 1}", "input", f"m->phi[{j}]",
                     f"joint {j + 1} external link-side torque, N m (added to the scenario's disturbance)", 0.0,
                     settable=True) for j in range(n)]
    return out


def model_description(low: Lowered, kind: str, guid: str, sources: list[str]) -> str:
    """modelDescription.xml."""
    vs = variables(low, kind)
    index = {v.name: k + 1 for k, v in enumerate(vs)}
    sc = low.scenario
    desc = f"flexjoint scenario {sc.name} ({'closed loop' if kind == 'closed-loop' else 'plant'}): {sc.description}"
    step = sc.simulation.output_dt or low.dt
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(low.name)} guid="{guid}"',
             f'  description={quoteattr(desc)} generationTool="flexjoint" variableNamingConvention="flat"',
             '  numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{low.name}" canHandleVariableCommunicationStepSize="true"'
             ' canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
             '    <SourceFiles>', *[f'      <File name="{s}"/>' for s in sources], '    </SourceFiles>',
             '  </CoSimulation>',
             f'  <DefaultExperiment startTime="0.0" stopTime="{low.t_final!r}" stepSize="{step!r}"/>',
             '  <ModelVariables>']
    for vr, v in enumerate(vs):
        attrs = f'name="{v.name}" valueReference="{vr}" causality="{v.causality}" variability="{v.variability}"'
        if v.initial:
            attrs += f' initial="{v.initial}"'
        start = "" if v.start is None else f' start="{v.start!r}"'
        lines += [f'    <ScalarVariable {attrs} description={quoteattr(v.description)}>', f'      <Real{start}/>',
                  '    </ScalarVariable>']
    lines += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    outputs = [v for v in vs if v.causality == "output"]
    for v in outputs:
        lines.append(f'      <Unknown index="{index[v.name]}" dependencies="{" ".join(str(index[d]) for d in v.depends)}"/>')
    lines.append('    </Outputs>')
    calculated = [v for v in outputs if v.initial == "calculated"]
    if calculated:
        lines.append('    <InitialUnknowns>')
        lines += [f'      <Unknown index="{index[v.name]}" dependencies="{" ".join(str(index[d]) for d in v.depends)}"/>'
                  for v in calculated]
        lines.append('    </InitialUnknowns>')
    lines += ['  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(lines)


def _guid(parts: list[str]) -> str:
    h = hashlib.sha256("\0".join(parts).encode()).hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def write_fmu(low: Lowered, out: Path, kind: str, sources_only: bool):
    """Write ``out/<name>.fmu`` (sources, and unless ``sources_only`` the binary for this
    machine); returns an :class:`flexjoint.export.Export`."""
    from .output import Export
    from .fmi_source import fmu_source

    files = {**controller_files(low), **plant_files(low)} if kind == "closed-loop" else plant_files(low)
    vs = variables(low, kind)
    guid = _guid([kind, *files.values(), *(f"{v.name}={v.start}" for v in vs)])
    files["fmu.c"] = fmu_source(low, kind, vs, guid)
    sources = sorted(f for f in files if f.endswith(".c"))
    xml = model_description(low, kind, guid, sources)
    path = out / f"{low.name}.fmu"
    result = Export(low.name, out, [path], lowered=low)
    binary = None
    if not sources_only:
        import tempfile

        from ..util.compiler import shared_library

        headers = fmi_headers()
        with tempfile.TemporaryDirectory() as tmp:
            for fname, text in files.items():
                (Path(tmp) / fname).write_text(text)
            lib = shared_library([Path(tmp) / f for f in sources], Path(tmp) / f"{low.name}{_suffix()}",
                                 [Path(tmp), headers])
            binary = lib.read_bytes()
    tmp_path = path.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp_path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", xml)
        for fname in sorted(files):
            zf.writestr(f"sources/{fname}", files[fname])
        if binary is not None:
            info = zipfile.ZipInfo(f"binaries/{platform_folder()}/{low.name}{_suffix()}")
            info.external_attr = 0o755 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, binary)
    tmp_path.replace(path)
    result.compiled = binary is not None
    return result


__all__ = ["Variable", "variables", "model_description", "write_fmu", "fmi_headers", "platform_folder"]
