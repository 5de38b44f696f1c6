"""Commands about the experience store: `store info|query|validate|compact|merge|delete|
empty-trash|models|proposals` and `collect`."""

from __future__ import annotations

import datetime as dt
import decimal
import math
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.markup import escape
from rich.table import Table

from sgmorph.config import load_config
from sgmorph.store import PURPOSES, Store, compact, validate
from sgmorph_cli import common


def jsonable(value: Any) -> Any:
    """Query values as JSON: times as ISO 8601 strings, decimals as numbers."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, decimal.Decimal):
        return int(value) if value == value.to_integral_value() else float(value)
    if isinstance(value, (dt.datetime, dt.date, dt.time)) or hasattr(value, "isoformat"):
        return value.isoformat()
    if isinstance(value, bytes):
        return value.hex()
    return value


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return "" if value is None else str(jsonable(value))


def _print_rows(rows: list[dict[str, Any]], title: str | None = None) -> None:
    """Rows as a table that fits the terminal (80 columns where it is not one), see
    common.fitted_table: headers whole, long values cut short (--json has them whole)."""
    headers = list(rows[0]) if rows else []
    cells = [[_fmt(v) for v in row.values()] for row in rows]
    common.console.print(common.fitted_table(headers, cells, common.console.width, title))


def _when(value: Any) -> str:
    """A creation time as 'YYYY-MM-DD HH:MM' (UTC), short enough for a table."""
    return value.strftime("%Y-%m-%d %H:%M") if hasattr(value, "strftime") else _fmt(value)


def _print_report(report: Any, json_out: bool, verb: str) -> None:
    if json_out:
        common.print_json(report.as_dict())
    else:
        for line in report.merged:
            common.console.print(f"merged {line}")
        for path in report.removed:
            common.console.print(f"removed {path}")
        for move in report.quarantined:
            common.console.print(f"[yellow]quarantined[/] {move}", highlight=False, soft_wrap=True)
        for note in report.notes:
            common.console.print(f"note: {note}", highlight=False, soft_wrap=True)
        for path in report.leftovers:
            common.console.print(f"[yellow]leftover[/] {path} (ignored by readers; remove with --fix)")
        for problem in report.problems:
            common.err_console.print(f"[bold red]problem:[/] {problem}", highlight=False, soft_wrap=True)
        if report.ok and verb == "compact":
            common.console.print(f"compact: ok ({report.files} files merged, {len(report.removed)} leftovers removed)")
        elif report.ok:
            common.console.print(f"validate: ok ({report.files} files, {report.episodes} episodes, {report.steps} steps)")
    if not report.ok:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    store_app = typer.Typer(help="Inspect, query, validate, compact, merge and edit the experience store.", no_args_is_help=True)
    app.add_typer(store_app, name="store")

    @store_app.command("info")
    def info(
        store: Path = common.StoreOption,
        by: str = typer.Option("design", "--by", help="Group each morphology's episodes by design, or by policy (the policy, its model and the purpose of the batches)."),
        json_out: bool = common.JsonOption,
    ) -> None:
        """Episodes, steps, mean and best return and sources per morphology and design (or policy)."""
        from sgmorph.store.store import SUMMARY_GROUPS

        common.check_choice(by, SUMMARY_GROUPS, "--by")
        rows = common.run(lambda: Store(common.store_path(store), must_exist=True).summary(by))
        if json_out:
            common.print_json(jsonable(rows))
            return
        if not rows:
            common.console.print(f"the store {common.store_path(store)} holds no episodes")
        keys = sorted({(r["family"], r["morphology"]) for r in rows})
        for fam, morph in keys:
            mine = [{k: v for k, v in r.items() if k not in ("family", "morphology")} for r in rows
                    if (r["family"], r["morphology"]) == (fam, morph)]
            _print_rows(mine, title=f"{fam}/{morph}")

    @store_app.command("query")
    def query(
        sql: str = typer.Argument(..., help="One read-only SQL statement over episodes, steps, morphologies, models, proposals."),
        store: Path = common.StoreOption,
        json_out: bool = typer.Option(False, "--json", help="Print every row as JSON instead of a table."),
        csv: Path = typer.Option(None, "--csv", help="Write every row to this CSV file (atomically) instead of printing."),
        limit: int = typer.Option(1000, "--limit", min=1, help="Rows shown in the table (--json and --csv have them all)."),
        timeout: float = typer.Option(None, "--timeout", help="Stop the query after this many seconds (exit 1)."),
    ) -> None:
        """Run a read-only SQL query (DuckDB) over the store's views."""
        if json_out and csv is not None:
            common.usage_error("--json and --csv are alternatives: give one")
        if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
            raise typer.BadParameter(f"must be a positive number of seconds, not {timeout}", param_hint="--timeout")

        def opened() -> Store:
            return Store(common.store_path(store), must_exist=True)

        if csv is not None:
            n = common.run(lambda: opened().query_csv(sql, csv, timeout=timeout))
            common.console.print(f"wrote {n} row{'s' if n != 1 else ''} to {escape(str(csv))}", highlight=False, soft_wrap=True)
        elif json_out:
            common.print_json(jsonable(common.run(lambda: opened().query(sql, timeout=timeout))))
        else:
            rows, total = common.run(lambda: opened().query_head(sql, limit, timeout=timeout))
            _print_rows(rows)
            if total > len(rows):
                common.console.print(f"{total - len(rows)} more rows not shown ({total} in all; raise --limit, "
                                     "or use --json or --csv PATH for every row)", highlight=False, soft_wrap=True)

    @store_app.command("validate")
    def validate_cmd(
        store: Path = common.StoreOption,
        fix: bool = typer.Option(False, "--fix", help="Remove leftovers of interrupted writes; move damaged batches to <store>/quarantine/."),
        strict: bool = typer.Option(False, "--strict", help="Count leftovers as problems."),
        env: str = typer.Option(None, "--env", help="Family name or .json file the store is read with: a stored body that differs from its spec under the same id is a problem (default: each stored family's own spec, where sgmorph finds it by name)."),
        json_out: bool = common.JsonOption,
    ) -> None:
        """Check every file (schema, page checksums, episodes metadata), every registered checkpoint and every stored body against its family spec; exit 1 on problems."""
        report = common.run(lambda: validate(Store(common.store_path(store), must_exist=True), fix=fix, strict=strict,
                                             env=env))
        _print_report(report, json_out, "validate")

    @store_app.command("compact")
    def compact_cmd(store: Path = common.StoreOption, json_out: bool = common.JsonOption) -> None:
        """Merge small batch files of each morphology atomically and remove leftovers."""
        report = common.run(lambda: compact(Store(common.store_path(store), must_exist=True)))
        _print_report(report, json_out, "compact")

    @store_app.command("merge")
    def merge_cmd(
        sources: list[Path] = typer.Argument(..., help="Stores to merge into --store (other runs, machines, collaborators)."),
        store: Path = common.StoreOption,
        json_out: bool = common.JsonOption,
    ) -> None:
        """Copy the episodes and registered models of SRC... into --store; what it holds already is skipped."""
        from sgmorph.store.merge import merge

        roots = [common.store_path(src) for src in sources]
        report = common.run(lambda: merge([Store(r, must_exist=True) for r in roots],
                                          Store(common.store_path(store, write=True))))
        if json_out:
            common.print_json(report.as_dict())
            return
        common.console.print(
            f"merged {len(roots)} store{'s' if len(roots) != 1 else ''} into {common.store_path(store)}: "
            f"{report.batches} batches ({report.episodes} episodes, {report.steps} steps), {report.models} models, "
            f"{report.proposals} proposal files copied; {report.skipped_batches} batches, {report.skipped_models} "
            f"models and {report.skipped_proposals} proposal files it held already", highlight=False, soft_wrap=True)

    @store_app.command("delete")
    def delete_cmd(
        where: str = typer.Option(..., "--where", help="SQL condition over the episodes view, e.g. \"policy = 'specialist'\" or \"batch = '...'\"."),
        dry_run: bool = typer.Option(False, "--dry-run", help="List the episodes it would remove and change nothing."),
        store: Path = common.StoreOption,
        json_out: bool = common.JsonOption,
    ) -> None:
        """Remove the episodes --where chooses: their batch files go to <store>/trash/ (see store empty-trash)."""
        from sgmorph.store.edit import delete

        report = common.run(lambda: delete(Store(common.store_path(store), must_exist=True), where, dry_run))
        if json_out:
            common.print_json(jsonable(report.as_dict()))
            return
        if report.episodes:
            _print_rows(report.episodes, title="would remove" if dry_run else "removed")
        verb = "would remove" if dry_run else "removed"
        common.console.print(f"{verb} {len(report.episodes)} episodes ({report.steps} steps)"
                             + ("" if dry_run or not report.episodes else
                                f"; {len(report.moved)} files moved to {common.store_path(store) / 'trash'}, "
                                f"{len(report.rewritten)} batch files rewritten without them"),
                             highlight=False, soft_wrap=True)

    @store_app.command("empty-trash")
    def empty_trash_cmd(store: Path = common.StoreOption, json_out: bool = common.JsonOption) -> None:
        """Delete for good what store delete moved to <store>/trash/."""
        from sgmorph.store.edit import empty_trash

        files = common.run(lambda: empty_trash(Store(common.store_path(store), must_exist=True)))
        if json_out:
            common.print_json({"ok": True, "deleted": files})
        else:
            common.console.print(f"deleted {len(files)} files from the trash", highlight=False)

    @store_app.command("models")
    def models_cmd(store: Path = common.StoreOption, json_out: bool = common.JsonOption) -> None:
        """Registered models: kind, family, parent, iterations, interrupted or not, device, created."""
        from sgmorph.store.inventory import model_rows

        rows = common.run(lambda: model_rows(Store(common.store_path(store), must_exist=True)))
        if json_out:
            common.print_json(jsonable(rows))
        elif not rows:
            common.console.print(f"the store {common.store_path(store)} holds no models", highlight=False)
        else:
            _print_rows([{"model": r["model_id"], "kind": r["kind"], "family": r["family"], "parent": r["parent"],
                          "iters": r["iterations"], "stopped": "yes" if r["interrupted"] else "",
                          "device": r["device"], "created": _when(r["created_at"])} for r in rows])

    @store_app.command("proposals")
    def proposals_cmd(store: Path = common.StoreOption, json_out: bool = common.JsonOption) -> None:
        """Proposal sets: the model that scored them, their designs, scores and the selected one."""
        from sgmorph.store.inventory import proposal_sets

        rows = common.run(lambda: proposal_sets(Store(common.store_path(store), must_exist=True)))
        if json_out:
            common.print_json(jsonable(rows))
        elif not rows:
            common.console.print(f"the store {common.store_path(store)} holds no proposals", highlight=False)
        else:
            _print_rows([{"set": r["proposal_set"], "model": r["model_id"], "designs": r["designs"],
                          "best": r["best_score"], "worst": r["worst_score"], "selected": r["selected"],
                          "created": _when(r["created_at"])} for r in rows])

    @app.command("collect")
    def collect_cmd(
        env: str = typer.Option(..., "--env", help="Family name (or path of a family .json)."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (see `sgmorph envs`)."),
        design: str = typer.Option(None, "--design", help="v1,v2,... in the order of the design parameters, or random (default: random; with --policy specialist the model's design)."),
        episodes: int = typer.Option(10, "--episodes", min=1, help="Number of episodes."),
        policy: str = typer.Option("random", "--policy", help="Policy that acts: random, sac (a specialist trained online), or specialist (a stored one, --model)."),
        model: str = typer.Option(None, "--model", help="With --policy specialist: model id of the stored specialist (sgmorph store query 'SELECT model_id FROM models')."),
        deterministic: bool = typer.Option(False, "--deterministic", help="With --policy specialist: act with the mean action instead of sampling."),
        save: bool = typer.Option(True, "--save/--no-save", help="With --policy sac: save and register the trained specialist (its model id is printed)."),
        video: Path = typer.Option(None, "--video", help="Film the last episode to this .gif or .mp4 (side-on camera, replaying its stored states)."),
        from_generalist: bool = typer.Option(False, "--from-generalist", help="With --policy sac: start from the specialist distilled for this design (sgmorph distill), or distill one now from the newest generalist."),
        train_iters: int = typer.Option(None, "--train-iters", min=0, help="With --policy sac: SAC updates after each episode (default 1000)."),
        distill_iters: int = typer.Option(None, "--distill-iters", min=1, help="With --from-generalist and no specialist distilled for this design yet: transfer updates (default 20000)."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the design sample, the policy and the resets."),
        max_steps: int = typer.Option(600, "--max-steps", min=1, help="Truncate episodes after this many steps."),
        flush_every: int = typer.Option(10, "--flush-every", min=1, help="Episodes per committed batch file."),
        purpose: str = typer.Option("training", "--purpose", help="training or evaluation: evaluation episodes are stored but kept out of training unless asked for."),
        no_store: bool = typer.Option(False, "--no-store", help="Run the episodes and write nothing to the store (prints their returns)."),
        device: str = typer.Option("auto", "--device", help="With --policy sac: " + common.DeviceOption.help),
        threads: int = common.ThreadsOption,
        store: Path = common.StoreOption,
        json_out: bool = common.JsonOption,
    ) -> None:
        """Run a policy on a PyBullet robot (G, ξ) and commit its episodes to the store."""
        from sgmorph.collect import RandomPolicy, collect
        from sgmorph.morphology import find_family

        common.check_choice(policy, ("random", "sac", "specialist"), "--policy")
        if policy != "sac" and (from_generalist or train_iters is not None):
            common.usage_error("--from-generalist and --train-iters need --policy sac")
        if (policy == "specialist") != (model is not None):
            common.usage_error("--policy specialist needs --model ID, and --model needs --policy specialist")
        if deterministic and policy != "specialist":
            common.usage_error("--deterministic needs --policy specialist")
        if distill_iters is not None and not from_generalist:
            common.usage_error("--distill-iters needs --from-generalist")
        if policy != "sac" and device != "auto":
            common.usage_error("--device needs --policy sac")
        common.check_choice(purpose, PURPOSES, "--purpose")
        if no_store and (video is not None or (policy == "sac" and save)):
            common.usage_error("--no-store writes nothing: it cannot go with --video or --policy sac --save (give --no-save)")
        chosen_device = common.use_device(device) if policy == "sac" else None
        if policy != "random":  # a random policy runs no torch: no need to load it
            common.set_threads(threads)

        def work() -> dict[str, Any]:
            from sgmorph.rl.specialist_policy import save_collected, stored_design, stored_specialist_policy
            from sgmorph.sim.render import film_episode, video_path

            root = common.store_path(store, write=not no_store)  # before any episode is simulated
            morph = find_family(env, Store(root)).morphology(morphology)
            if video is not None:
                video_path(video)  # a bad suffix fails before the episodes run
            if policy == "specialist" and design is None:
                chosen = stored_design(Store(root, must_exist=True), model)
            else:
                chosen = common.parse_design(design or "random")
            if chosen != "random":
                chosen = morph.validate_design(chosen).tolist()
            columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn(),
                       TextColumn("{task.fields[info]}"))
            with common.progress(*columns, hidden=json_out) as bar:
                task = bar.add_task("episode", total=episodes, info="")

                def show(event: dict[str, Any]) -> None:
                    bar.update(task, completed=event["episode"], info=f"steps {event['steps']}  return {event['return']:.3f}")
                    if event["committed"]:
                        n = len(event["committed"])
                        bar.console.print(f"committed {n} episode{'s' if n != 1 else ''}: {' '.join(event['committed'])}",
                                          highlight=False, soft_wrap=True)

                if policy == "sac":
                    from sgmorph.rl.specialist_policy import specialist_policy

                    chosen = morph.design_space.sample(seed=seed).tolist() if chosen == "random" else chosen
                    config = load_config(overrides=[f"distill.iterations={distill_iters}"] if distill_iters else [])
                    distill_task = None

                    def distilling(iteration: int, metrics: dict[str, float]) -> None:
                        nonlocal distill_task
                        if distill_task is None:  # a bar only when a specialist is distilled now, not reused
                            distill_task = bar.add_task("distill", total=config.distill.iterations, info="")
                        bar.update(distill_task, completed=iteration)

                    acting = specialist_policy(Store(root), morph, np.asarray(chosen), config,
                                               train_iters=train_iters, from_generalist=from_generalist, seed=seed,
                                               distill_progress=distilling, device=chosen_device)
                elif policy == "specialist":
                    acting = stored_specialist_policy(Store(root, must_exist=True), morph, model,
                                                      deterministic, seed)
                else:
                    acting = RandomPolicy(morph.dof, seed)
                result = collect(None if no_store else Store(root), morph, chosen, episodes,
                                 acting, seed, progress=show,
                                 flush_every=flush_every, max_steps=max_steps, purpose=purpose)
                if policy == "sac" and save:
                    result["model_id"] = save_collected(Store(root), acting, morph,
                                                        np.asarray(result["design"]), config, result, seed)
                if video is not None and result["episode_ids"]:
                    film = bar.add_task("film", total=None, info="")
                    result["video"] = str(film_episode(Store(root), result["episode_ids"][-1], video,
                                                       lambda k, n: bar.update(film, completed=k, total=n)))
                return result

        result = common.run(work)
        if chosen_device is not None:
            common.print_device(chosen_device)
        if json_out:
            common.print_json(result)
        else:
            for key, value in result.items():
                if key != "episode_ids":
                    common.console.print(f"{key}: {escape(_fmt(value))}", highlight=False)
