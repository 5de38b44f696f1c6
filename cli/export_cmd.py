"""`sgmorph export`: a stored specialist as a policy file for the robot's computer, or a robot
(G, ξ) as a URDF or MJCF file to build or simulate it elsewhere."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from sgmorph_cli import errors, options, output

POLICY_FORMATS = ("onnx",)
ROBOT_FORMATS = ("urdf", "mjcf")


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        model: str = typer.Option(None, "--model", help="Model id of a stored specialist, for --format onnx "
                                  "(sgmorph store query 'SELECT model_id, kind FROM models')."),
        env: str = typer.Option(None, "--env", help="The robot's family (name or path of a family .json), "
                                "for --format urdf or mjcf."),
        morphology: str = typer.Option(None, "--morphology", help="The robot's morphology id (see `sgmorph envs`)."),
        design: str = typer.Option(None, "--design", help="The robot's design: v1,v2,... in parameter order."),
        proposal: str = typer.Option(None, "--proposal", help="A proposal set recorded by `propose`: export its "
                                     "robot of --rank, instead of --env/--morphology/--design."),
        rank: int = typer.Option(None, "--rank", min=1, show_default=False,
                                 help="Which design of --proposal: 1 (the default) is the best."),
        format: str = typer.Option(None, "--format", help="onnx (a --model's policy; the default with --model), "
                                   "urdf or mjcf (a robot)."),
        out: Path = typer.Option(None, "-o", "--out", help="The file to write: .onnx (default <model id>.onnx; its "
                                 "sidecar .json goes beside it), .urdf, or .xml/.mjcf for MJCF (default "
                                 "<family>-<morphology>.urdf / .xml). Its folder must exist."),
        force: bool = typer.Option(False, "--force", help="Replace the file(s) if they exist (without it an "
                                   "existing file is an error)."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Write a stored specialist as an ONNX policy (deterministic actions) with a sidecar JSON
        of the observation layout, its normalisation and the action scaling; or a robot, given
        or proposed, as URDF or MJCF: its links, joints, limits, masses, inertias and motors as
        sgmorph simulates it (docs/deploy.md)."""
        options.check_choice(format, POLICY_FORMATS + ROBOT_FORMATS, "--format")
        robot_given = [name for name, value in (("--env", env), ("--morphology", morphology), ("--design", design))
                       if value is not None]
        fmt = format or ("onnx" if model is not None else None)
        if fmt is None:
            errors.usage_error("export needs --model (a policy, --format onnx), or --format urdf or mjcf with a "
                               "robot (--env, --morphology, --design; or --proposal)")
        if fmt in POLICY_FORMATS:
            if model is None:
                errors.usage_error(f"--format {fmt} exports a stored specialist: give --model")
            if robot_given or proposal is not None:
                errors.usage_error(f"--format {fmt} exports the robot of --model's specialist: leave out "
                                   f"{(robot_given or ['--proposal'])[0]}")
            _export_policy(model, out, force, store, json_out)
            return
        if model is not None:
            errors.usage_error(f"--format {fmt} exports a robot, not a model: leave out --model")
        if proposal is not None and robot_given:
            errors.usage_error(f"--proposal names the robot: leave out {robot_given[0]}")
        if rank is not None and proposal is None:
            errors.usage_error("--rank picks a design of --proposal: give --proposal SET")
        if proposal is None and len(robot_given) < 3:
            errors.usage_error("a robot is --env, --morphology and --design together, or --proposal SET [--rank K]")
        values = None
        if proposal is None:
            values = options.parse_design(design)
            if isinstance(values, str):
                errors.usage_error("--design for export is the design's values (v1,v2,...), not 'random'")
        _export_robot(fmt, env, morphology, values, proposal, rank or 1, out, force, store, json_out)


def _export_policy(model: str, out: Path | None, force: bool, store: Path | None, json_out: bool) -> None:
    from sgmorph.rl.export import export_onnx
    from sgmorph.store import Store

    def work() -> dict[str, Any]:
        return export_onnx(Store(options.store_path(store), must_exist=True), model, out, force)

    result = errors.run(work)
    if json_out:
        output.print_json(result)
    else:
        output.console.print(f"wrote {result['onnx']} and {result['sidecar']} "
                             f"({result['family']}/{result['morphology']})", highlight=False, soft_wrap=True)


def _export_robot(fmt: str, env: str | None, morphology: str | None, design: list[float] | None,
                  proposal: str | None, rank: int, out: Path | None, force: bool, store: Path | None,
                  json_out: bool) -> None:
    from sgmorph.morphology import find_family
    from sgmorph.sim.robot_files import export_robot, proposed_robot, robot_file_path
    from sgmorph.store import Store

    def work() -> dict[str, Any]:
        if out is not None:
            robot_file_path(out, fmt, force)  # a bad -o fails before the robot is looked up or built
        if proposal is not None:
            robot, values = proposed_robot(Store(options.store_path(store)), proposal, rank)
        else:
            robot = find_family(env, Store(options.store_path(store))).morphology(morphology)  # type: ignore[arg-type]
            values = robot.validate_design(design)
        return export_robot(robot, values, fmt, out, force)

    result = errors.run(work)
    if json_out:
        output.print_json(result)
    else:
        output.console.print(f"wrote {result['path']} ({result['format'].upper()} of {result['family']}/"
                             f"{result['morphology']}, design {','.join(f'{v:g}' for v in result['design'])}; "
                             f"{result['joints']} joints, {result['total_mass']:.3f} kg)",
                             highlight=False, soft_wrap=True)
