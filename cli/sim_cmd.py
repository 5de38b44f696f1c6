"""Commands about robots: `envs` lists the families, `render` draws a robot or films an episode."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgmorph.morphology import Family, Morphology, family_names, find_family
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output


def resolve_design(morphology: Morphology, text: str, seed: int | None) -> list[float]:
    """--design values or 'random' (seeded) for a morphology, validated against its bounds."""
    parsed = options.parse_design(text)
    if parsed == "random":
        return morphology.design_space.sample(seed=seed).tolist()
    return morphology.validate_design(parsed).tolist()


def envs_json(families: list[Family]) -> list[dict]:
    """The `envs --json` document (docs/cli.md, schemas/cli/envs.schema.json), with each node's
    joint (`joints`, Morphology.joints)."""
    out = []
    for fam in families:
        out.append(
            {
                "name": fam.name,
                "description": fam.description,
                "morphologies": [
                    {**{k: m.to_json()[k] for k in ("id", "description", "dof", "nodes", "parents", "params")},
                     "joints": m.joints()}
                    for m in fam.morphologies
                ],
            }
        )
    return out


def listed_families(env: str | None, root: Path) -> list[Family]:
    """--env's family, else every family: built-in, on $SGMORPH_FAMILY_PATH, then those the store
    at `root` holds (none when there is no store there: then DuckDB is not even imported)."""
    store = None
    if root.exists():
        from sgmorph.store import Store

        store = Store(root)
    if env:
        return [find_family(env, store)]
    names = family_names()
    if store is not None:
        names += sorted({r["family"] for r in store.morphology_rows()} - set(names))
    return [find_family(name, store) for name in names]


def _joint_table(m: dict[str, Any]) -> Table:
    table = Table(title=f"{m['id']}: joints (rad, N·m)", title_justify="left")
    for col in ("node", "parent", "rest\nangle", "range\n(rest)", "range\n(straight)", "max\ntorque", "spring", "damping"):
        table.add_column(col, justify="left" if col in ("node", "parent") else "right")
    for j in m["joints"]:
        lo, hi = j["range_from_straight"]
        table.add_row(j["name"], j["parent"], f"{j['rest_angle']:g}", f"±{j['range'][1]:g}", f"[{lo:.3g}, {hi:.3g}]",
                      f"{j['max_torque']:g}", f"{j['stiffness']:g}", f"{j['damping']:g}")
    return table


def register(app: typer.Typer) -> None:
    @app.command("envs")
    def envs(
        env: str = typer.Option(None, "--env", help="Only this family (name or path of a family .json)."),
        detail: bool = typer.Option(False, "--detail", help="Also list each node's rest angle, motor range, torque limit, spring and damping."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """List robot families (built-in, on $SGMORPH_FAMILY_PATH, and those the store holds), their
        morphologies (graphs) and design parameters."""
        data = errors.run(lambda: envs_json(listed_families(env, options.store_path(store))))
        if json_out:
            output.print_json(data)
            return
        for fam in data:
            table = Table(title=f"{fam['name']}: {fam['description']}", title_justify="left")
            for col in ("morphology", "DoF", "nodes (parent)", "design parameters"):
                table.add_column(col)
            for m in fam["morphologies"]:
                nodes = ", ".join(
                    f"{n}({'torso' if p < 0 else m['nodes'][p]})" for n, p in zip(m["nodes"], m["parents"])
                )
                kinds = sorted({prm["name"].split(".")[1] for prm in m["params"]})
                bounds = "; ".join(
                    f"{k} [{prm['low']:g}, {prm['high']:g}]"
                    for k in kinds
                    for prm in [next(x for x in m["params"] if x["name"].endswith("." + k))]
                )
                table.add_row(m["id"], str(m["dof"]), nodes, f"{len(m['params'])} values: {bounds}")
            output.console.print(table)
            if detail:
                for m in fam["morphologies"]:
                    output.console.print(_joint_table(m))

    @app.command("render")
    def render(
        env: str = typer.Option(None, "--env", help="Family name or path of a family .json."),
        morphology: str = typer.Option(None, "--morphology", help="Morphology id (see `sgmorph envs`)."),
        design: str = typer.Option("random", "--design", help="v1,v2,... in parameter order, or 'random'."),
        episode: str = typer.Option(None, "--episode", help="Film this stored episode instead (its id: sgmorph store query 'SELECT episode_id FROM episodes')."),
        out: Path = typer.Option(None, "-o", "--out", help="File to write: a .png of a robot (default robot.png), or a .gif/.mp4 film of --episode (default run.gif)."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed for --design random."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Save a side-on PNG of a robot (G, ξ) in its start pose, or film a stored episode (--episode)."""
        if episode is None and (env is None or morphology is None):
            errors.usage_error("render needs --env and --morphology (a robot), or --episode (a film)")
        if episode is not None and env is not None or episode is not None and morphology is not None:
            errors.usage_error("--episode films a stored episode of its own robot: leave out --env and --morphology")

        def picture() -> dict[str, Any]:
            from sgmorph.sim.render import render_design  # PyBullet: only when a robot is drawn
            from sgmorph.store import Store

            m = find_family(env, Store(options.store_path(store))).morphology(morphology)
            chosen = resolve_design(m, design, seed)
            path = render_design(m, chosen, out or Path("robot.png"))
            return {"path": str(path), "family": m.family, "morphology": m.id, "design": chosen}

        def film() -> dict[str, Any]:
            from sgmorph.sim.render import film_episode, video_path
            from sgmorph.store import Store

            path = video_path(out or Path("run.gif"))
            st = Store(options.store_path(store), must_exist=True)
            columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn())
            with output.progress(*columns, hidden=json_out) as bar:
                task = bar.add_task("frames", total=None)
                written = film_episode(st, episode, path, lambda k, n: bar.update(task, completed=k, total=n))
            return {"path": str(written), "episode": episode}

        result = errors.run(picture if episode is None else film)
        if json_out:
            output.print_json(result)
        else:
            output.console.print(f"wrote {result['path']}", highlight=False)


__all__ = ["register", "resolve_design"]
