"""Commands about the experience store: `store info|query|validate|compact|merge|delete|
empty-trash|settings|models|proposals` and `collect`."""

from __future__ import annotations

import datetime as dt
import decimal
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.markup import escape

from sgmorph_cli import errors, options, output

if TYPE_CHECKING:
    from sgmorph.store import Store


def open_store(root: Path, must_exist: bool = False) -> Store:
    """sgmorph.store.Store(root, must_exist), imported only when a command opens a store (DuckDB,
    pyarrow and numpy cost a fifth of a second, which `--help` and usage errors do not pay)."""
    from sgmorph.store import Store

    return Store(root, must_exist=must_exist)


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


def fmt_value(value: Any) -> str:
    """A value in a table cell: floats to 4 significant digits, lists in brackets, None empty."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(fmt_value(v) for v in value) + "]"
    return "" if value is None else str(jsonable(value))


def _print_rows(rows: list[dict[str, Any]], title: str | None = None) -> None:
    """Rows as a table that fits the terminal (80 columns where it is not one), see
    output.fitted_table: headers whole, long values cut short (--json has them whole)."""
    headers = list(rows[0]) if rows else []
    cells = [[fmt_value(v) for v in row.values()] for row in rows]
    output.console.print(output.fitted_table(headers, cells, output.console.width, title))


def _when(value: Any) -> str:
    """A creation time as 'YYYY-MM-DD HH:MM' (UTC), short enough for a table."""
    return value.strftime("%Y-%m-%d %H:%M") if hasattr(value, "strftime") else fmt_value(value)


def _print_listing(store: Path | None, json_out: bool, what: str, read: Any, shown: Any) -> None:
    """`store models` and `store proposals`: the rows `read(store)` gives, as JSON or as a table of
    `shown(row)` (or one line when there are none)."""
    rows = errors.run(lambda: read(open_store(options.store_path(store), must_exist=True)))
    if json_out:
        output.print_json(jsonable(rows))
    elif not rows:
        output.console.print(f"the store {options.store_path(store)} holds no {what}", highlight=False)
    else:
        _print_rows([shown(r) for r in rows])


def _print_report(report: Any, json_out: bool, verb: str) -> None:
    if json_out:
        output.print_json(report.as_dict())
    else:
        for line in report.merged:
            output.console.print(f"merged {line}")
        for path in report.removed:
            output.console.print(f"removed {path}")
        for move in report.quarantined:
            output.console.print(f"[yellow]quarantined[/] {move}", highlight=False, soft_wrap=True)
        for note in report.notes:
            output.console.print(f"note: {note}", highlight=False, soft_wrap=True)
        for path in report.leftovers:
            output.console.print(f"[yellow]leftover[/] {path} (ignored by readers; remove with --fix)")
        for problem in report.problems:
            output.err_console.print(f"[bold red]problem:[/] {problem}", highlight=False, soft_wrap=True)
        if report.ok and verb == "compact":
            output.console.print(f"compact: ok ({report.files} files merged, {len(report.removed)} leftovers removed)")
        elif report.ok:
            output.console.print(f"validate: ok ({report.files} files, {report.episodes} episodes, {report.steps} steps)")
    if not report.ok:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    store_app = typer.Typer(help="Inspect, query, validate, compact, merge and edit the experience store.", no_args_is_help=True)
    app.add_typer(store_app, name="store")

    @store_app.command("info")
    def info(
        store: Path = options.StoreOption,
        by: str = typer.Option("design", "--by", help="Group each morphology's episodes by design, or by policy (the policy, its model and the purpose of the batches)."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Episodes, steps, mean and best return and sources per morphology and design (or policy)."""
        from sgmorph.store.store import SUMMARY_GROUPS

        options.check_choice(by, SUMMARY_GROUPS, "--by")
        rows = errors.run(lambda: open_store(options.store_path(store), must_exist=True).summary(by))
        if json_out:
            output.print_json(jsonable(rows))
            return
        if not rows:
            output.console.print(f"the store {options.store_path(store)} holds no episodes")
        keys = sorted({(r["family"], r["morphology"]) for r in rows})
        for fam, morph in keys:
            mine = [{k: v for k, v in r.items() if k not in ("family", "morphology")} for r in rows
                    if (r["family"], r["morphology"]) == (fam, morph)]
            _print_rows(mine, title=f"{fam}/{morph}")

    @store_app.command("query")
    def query(
        sql: str = typer.Argument(..., help="One read-only SQL statement over episodes, steps, morphologies, models, proposals."),
        store: Path = options.StoreOption,
        json_out: bool = typer.Option(False, "--json", help="Print every row as JSON instead of a table."),
        csv: Path = typer.Option(None, "--csv", help="Write every row to this CSV file (atomically) instead of printing."),
        limit: int = typer.Option(1000, "--limit", min=1, help="Rows shown in the table (--json and --csv have them all)."),
        timeout: float = typer.Option(None, "--timeout", parser=options.finite_float, help="Stop the query after this many seconds (exit 1)."),
    ) -> None:
        """Run a read-only SQL query (DuckDB) over the store's views."""
        if json_out and csv is not None:
            errors.usage_error("--json and --csv are alternatives: give one")
        if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
            raise typer.BadParameter(f"must be a positive number of seconds, not {timeout}", param_hint="--timeout")

        def opened() -> Store:
            return open_store(options.store_path(store), must_exist=True)

        if csv is not None:
            n = errors.run(lambda: opened().query_csv(sql, csv, timeout=timeout))
            output.console.print(f"wrote {n} row{'s' if n != 1 else ''} to {escape(str(csv))}", highlight=False, soft_wrap=True)
        elif json_out:
            output.print_json(jsonable(errors.run(lambda: opened().query(sql, timeout=timeout))))
        else:
            rows, total = errors.run(lambda: opened().query_head(sql, limit, timeout=timeout))
            _print_rows(rows)
            if total > len(rows):
                output.console.print(f"{total - len(rows)} more rows not shown ({total} in all; raise --limit, "
                                     "or use --json or --csv PATH for every row)", highlight=False, soft_wrap=True)

    @store_app.command("validate")
    def validate_cmd(
        store: Path = options.StoreOption,
        fix: bool = typer.Option(False, "--fix", help="Remove leftovers of interrupted writes; move damaged batches to <store>/quarantine/."),
        strict: bool = typer.Option(False, "--strict", help="Count leftovers as problems."),
        env: str = typer.Option(None, "--env", help="Family name or .json file the store is read with: a stored body that differs from its spec under the same id is a problem (default: each stored family's own spec, where sgmorph finds it by name)."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Check every file (schema, page checksums, episodes metadata), every registered checkpoint and every stored body against its family spec; exit 1 on problems."""
        from sgmorph.store import validate

        report = errors.run(lambda: validate(open_store(options.store_path(store), must_exist=True), fix=fix, strict=strict,
                                             env=env))
        _print_report(report, json_out, "validate")

    @store_app.command("compact")
    def compact_cmd(store: Path = options.StoreOption, json_out: bool = options.JsonOption) -> None:
        """Merge small batch files of each morphology atomically and remove leftovers."""
        from sgmorph.store import compact

        report = errors.run(lambda: compact(open_store(options.store_path(store), must_exist=True)))
        _print_report(report, json_out, "compact")

    @store_app.command("merge")
    def merge_cmd(
        sources: list[Path] = typer.Argument(..., help="Stores to merge into --store (other runs, machines, collaborators)."),
        store: Path = options.StoreOption,
        include_deleted: bool = typer.Option(False, "--include-deleted", help="Bring back batches --store deleted (store delete) that a source still holds; by default they stay deleted."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Copy the episodes and registered models of SRC... into --store; what it holds already, or deleted, is skipped."""
        from sgmorph.store.merge import merge

        roots = [options.store_path(src) for src in sources]
        report = errors.run(lambda: merge([open_store(r, must_exist=True) for r in roots],
                                          open_store(options.store_path(store, write=True)), include_deleted))
        if json_out:
            output.print_json(report.as_dict())
            return
        output.console.print(
            f"merged {len(roots)} store{'s' if len(roots) != 1 else ''} into {options.store_path(store)}: "
            f"{report.batches} batches ({report.episodes} episodes, {report.steps} steps), {report.models} models, "
            f"{report.proposals} proposal files copied; {report.skipped_batches} batches, {report.skipped_models} "
            f"models and {report.skipped_proposals} proposal files it held already; {report.skipped_deleted} batches "
            f"it deleted left out" + (f", {report.restored} brought back" if include_deleted else "")
            + ("" if include_deleted or not report.skipped_deleted else " (--include-deleted brings them back)"),
            highlight=False, soft_wrap=True)

    @store_app.command("delete")
    def delete_cmd(
        where: str = typer.Option(..., "--where", help="SQL condition over the episodes view, e.g. \"policy = 'specialist'\" or \"batch = '...'\"."),
        dry_run: bool = typer.Option(False, "--dry-run", help="List the episodes it would remove and change nothing."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Remove the episodes --where chooses: their batch files go to <store>/trash/ (see store empty-trash)."""
        from sgmorph.store.edit import delete

        report = errors.run(lambda: delete(open_store(options.store_path(store), must_exist=True), where, dry_run))
        if json_out:
            output.print_json(jsonable(report.as_dict()))
            return
        if report.episodes:
            _print_rows(report.episodes, title="would remove" if dry_run else "removed")
        verb = "would remove" if dry_run else "removed"
        output.console.print(f"{verb} {len(report.episodes)} episodes ({report.steps} steps)"
                             + ("" if dry_run or not report.episodes else
                                f"; {len(report.moved)} files moved to {options.store_path(store) / 'trash'}, "
                                f"{len(report.rewritten)} batch files rewritten without them"),
                             highlight=False, soft_wrap=True)

    @store_app.command("empty-trash")
    def empty_trash_cmd(store: Path = options.StoreOption, json_out: bool = options.JsonOption) -> None:
        """Delete for good what store delete moved to <store>/trash/."""
        from sgmorph.store.edit import empty_trash

        files = errors.run(lambda: empty_trash(open_store(options.store_path(store), must_exist=True)))
        if json_out:
            output.print_json({"ok": True, "deleted": files})
        else:
            output.console.print(f"deleted {len(files)} files from the trash", highlight=False)

    @store_app.command("settings")
    def settings_cmd(
        store: Path = options.StoreOption,
        provenance: str = typer.Option(None, "--provenance", help="What the provenance of each batch written or merged in from now on records: full (host name, whole command line) or private (host name as a hash, paths cut to file names)."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Show the store's settings, or change them (--provenance)."""
        from sgmorph.store.settings import PROVENANCE_LEVELS, change_settings

        options.check_choice(provenance, PROVENANCE_LEVELS, "--provenance")
        root = options.store_path(store, write=provenance is not None)
        settings = errors.run(lambda: change_settings(open_store(root, must_exist=provenance is None).root, provenance))
        if json_out:
            output.print_json(settings)
        else:
            for key, value in settings.items():
                output.console.print(f"{key}: {value}", highlight=False)

    @store_app.command("models")
    def models_cmd(store: Path = options.StoreOption, json_out: bool = options.JsonOption) -> None:
        """Registered models: kind, iterations, interrupted or not, created, family, parent, device."""
        from sgmorph.store.inventory import model_rows

        _print_listing(store, json_out, "models", model_rows, lambda r: {
            "model": r["model_id"], "kind": r["kind"], "iters": r["iterations"],
            "stopped": "yes" if r["interrupted"] else "", "created": _when(r["created_at"]), "family": r["family"],
            "parent": r["parent"], "device": r["device"]})

    @store_app.command("proposals")
    def proposals_cmd(store: Path = options.StoreOption, json_out: bool = options.JsonOption) -> None:
        """Proposal sets: the model that scored them, their designs, scores and the selected one."""
        from sgmorph.store.inventory import proposal_sets

        _print_listing(store, json_out, "proposals", proposal_sets, lambda r: {
            "set": r["proposal_set"], "selected": r["selected"], "designs": r["designs"], "best": r["best_score"],
            "worst": r["worst_score"], "created": _when(r["created_at"]), "model": r["model_id"]})


