"""micbench impedance: the impedance a controller renders at a port, beside its target, and the port's passivity."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import FORMAT_HELP, SCENARIO_HELP, UsageError, app, figure_formats_option
from micbench.interrupts import held


def _band(text):
    """``F1:F2`` (Hz) as a pair of floats, or None."""
    if text is None:
        return None
    parts = text.split(":")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--band: must be F1:F2 in Hz (e.g. 0.1:50), got {text!r}") from None
    if not 0 < lo < hi:
        raise UsageError(f"--band: must be F1:F2 with 0 < F1 < F2 (Hz), got {text!r}")
    return lo, hi


@app.command()
def impedance(
    scenario: Path = typer.Argument(..., help=SCENARIO_HELP),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    port: str = typer.Option("object", "--port", "-p",
                             help="Where the external wrench acts and the motion is read: object, ee<i> (arm i's "
                                  "end-effector) or base (a moving base)."),
    at: Optional[float] = typer.Option(None, "--at", help="Operating point: the state a run reaches at this time, s (default: its end)."),
    at_equilibrium: bool = typer.Option(False, "--equilibrium",
                                        help="Linearise at the equilibrium Newton's method finds from the --at state "
                                             "(desired motion frozen there)."),
    band: Optional[str] = typer.Option(None, "--band", metavar="F1:F2",
                                       help="The band the table's largest errors are taken over, Hz (default: 0.01 Hz "
                                            "to a tenth of the Nyquist frequency)."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field (repeatable)."),
    out: Optional[str] = typer.Option(None, "--out", "-o",
                                      help="Folder for the files (default: results/impedance/SCENARIO_CONTROLLER_PORT/)."),
    formats: List[str] = typer.Option([], "--format", metavar="FORMAT", help=FORMAT_HELP),
):
    """The compliance a controller renders at a port, beside its target impedance, and the port's passivity.

    Linearises the sampled closed loop (as micbench stability does) with an
    external wrench at the port as input (unknown to the controller: an
    estimator sees one on the object as contact) and the port's displacement
    and velocity as outputs. Per coordinate it compares the displacement per
    unit wrench with the target 1/(M_d s^2 + K_d s + K_p), discretised by a
    zero-order hold at the control rate: the largest magnitude and phase
    errors over the band, where they first pass 10 % and 10 degrees, and the
    band where the two agree within 1 %. The port's sampled admittance (its
    displacement over each sample, per period, per unit wrench held over it:
    the work a held wrench does, exactly) is checked for passivity up to the
    Nyquist frequency.

    Writes impedance.md (the table and the verdict), impedance.csv (the
    responses on the grid) and bode.png (or --format's) into the folder.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.output.folders import output_path
        from micbench.scenario.loading import load_scenario
        from micbench.scenario.shipped import resolve_scenario
        from micbench.studies.isolation import run_isolated

    fmts = figure_formats_option(formats)
    limits = _band(band)
    out = output_path(out) if out is not None else None
    scenario = resolve_scenario(scenario)
    scn = load_scenario(scenario, set_)
    from micbench.plant import make_plant

    ports = make_plant(scn, source=str(scenario)).ports()  # (checked before the run to the operating point)
    if port not in ports:
        raise UsageError(f"--port: this scenario has the ports {', '.join(ports)}; got {port!r}")
    from micbench.output.files import safe_component
    from micbench.output.folders import file_group

    folder = out or Path("results") / "impedance" / f"{scn.name}_{safe_component(controller)}_{safe_component(port)}"
    # the controller's code runs in a child (run_isolated), which writes into the group; this process commits it
    with file_group(folder, "impedance") as group:

        def work(report):
            return _analyse(scn, scenario, controller, port, at, at_equilibrium, limits, group, fmts)

        written, group.remove = run_isolated(work, what=f"the impedance analysis of {scn.name} with {controller}")[0]
    typer.echo("wrote " + ", ".join(str(folder / n) for n in written))


def _analyse(scn, scenario, controller, port, at, at_equilibrium, band, group, formats):
    """The analysis, printed and written into ``group`` (in the child): the names written."""
    import numpy as np
    from rich.console import Console

    from micbench.analysis.impedance import port_admittance, rendered_impedance
    from micbench.analysis.passivity import port_passivity
    from micbench.analysis.stability import linearize
    from micbench.cli.app import fitted
    from micbench.cli.stability import operating_point
    from micbench.output.figures import figure_bytes, plot_rendered_impedance

    loop, *said = operating_point(scn, scenario, controller, at, at_equilibrium)
    notes = [n for n in said if n]
    sys_d, _ = linearize(loop, port=port)
    rendered = rendered_impedance(loop, sys_d, port=port, band=band)
    # (a finite-difference model is accurate to about 1e-7 of its scale: rounding of a lossless direction is no failure)
    passivity = port_passivity(port_admittance(sys_d, port), rtol=1e-6)
    verdict = _passivity_text(passivity, loop.period)
    table = rendered.table()
    console = Console()
    for note in notes:
        console.print(f"note: {note}")
    # one column per coordinate, a row per quantity: fits a terminal in the plane and in 3-D
    columns = [("", False)] + [(str(c), True) for c in table["coordinate"]]
    rows = [(str(k),) + tuple(f"{v:.4g}" for v in table[k]) for k in table.columns if k != "coordinate"]
    title = (f"{scn.name}, {controller}: compliance at the {port} port vs the {rendered.target_source}'s target "
             f"(band {rendered.band[0]:g}-{rendered.band[1]:g} Hz; nan: not up to Nyquist)")
    console.print(fitted(console, title, columns, rows, lead=False, text_columns=24, justify="right"))
    console.print(f"passivity at the {port} port: {verdict}")

    text = rendered.to_markdown() + "\n" + "".join(f"Note: {n}.\n\n" for n in notes) + f"Passivity at the {port} port: {verdict}.\n"
    (group / "impedance.md").write_text(text)
    series = {"frequency_hz": rendered.frequency}
    for c, name in enumerate(rendered.coordinates):
        for what, values in (("rendered", rendered.achieved[c]), ("target", rendered.target[c])):
            series[f"{name}_{what}_magnitude"] = np.abs(values)
            series[f"{name}_{what}_phase_deg"] = np.degrees(np.angle(values))
    import pandas as pd

    (group / "impedance.csv").write_text(pd.DataFrame(series).to_csv(index=False, float_format="%.10g", lineterminator="\n"))
    fig = plot_rendered_impedance(rendered)
    names = ["impedance.md", "impedance.csv"]
    for fmt in formats:
        (group / f"bode.{fmt}").write_bytes(figure_bytes(fig, fmt))
        names.append(f"bode.{fmt}")
    from micbench.output.figures import FIGURE_FORMATS

    # (the child's changes to the group do not reach the parent: what to remove goes back with the names)
    return names, list(group.remove) + [f"bode.{f}" for f in FIGURE_FORMATS if f not in formats]


def _passivity_text(result, period):
    """The passivity verdict in words (Hz)."""
    import math

    def hz(w):
        return f"{w / (2 * math.pi):.4g}"

    if result.passive:
        index = (f"index {result.index:.3g} (m/s per N)" if result.index > 0 else
                 f"index 0 within the tolerance ({result.index:.2g} m/s per N, |tolerance| {result.tolerance:.2g})")
        return f"passive up to Nyquist ({0.5 / period:g} Hz): {index}"
    bands = ", ".join(f"at {hz(lo)} Hz" if lo == hi else f"{hz(lo)}-{hz(hi)} Hz" for lo, hi in result.failing_bands)
    return (f"not passive: the admittance's Hermitian part is negative {bands}; worst {result.index:.3g} (m/s per N) at "
            f"{hz(result.worst_frequency)} Hz")
