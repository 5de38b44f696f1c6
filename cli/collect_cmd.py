"""`collect`: run a policy on a PyBullet robot and commit its episodes to the store."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from sgmorph.config import LearningConfig, load_config
from sgmorph.morphology.physics import EPISODE_STEPS
from sgmorph_cli import errors, options, output
from sgmorph_cli.store_cmd import fmt_value


def check_combinations(policy: str, given: dict[str, bool]) -> None:
    """The options that only some policies take, each a usage error with any other (`given`:
    whether each option was set)."""
    rules = (
        (given["--from-generalist"] or given["--train-iters"], policy == "sac",
         "--from-generalist and --train-iters need --policy sac"),
        (given["--model"] or policy == "specialist", given["--model"] and policy == "specialist",
         "--policy specialist needs --model ID, and --model needs --policy specialist"),
        (given["--deterministic"], policy == "specialist", "--deterministic needs --policy specialist"),
        (given["--distill-iters"], given["--from-generalist"], "--distill-iters needs --from-generalist"),
        (given["--device"], policy == "sac", "--device needs --policy sac"),
    )
    for used, allowed, message in rules:
        if used and not allowed:
            errors.usage_error(message)


def show_episodes(bar: Progress, total: int) -> Any:
    """The progress of collect's episodes on `bar`, and a line per committed batch."""
    task = bar.add_task("episode", total=total, info="")

    def show(event: dict[str, Any]) -> None:
        bar.update(task, completed=event["episode"], info=f"steps {event['steps']}  return {event['return']:.3f}")
        if event["committed"]:
            n = len(event["committed"])
            bar.console.print(f"committed {n} episode{'s' if n != 1 else ''}: {' '.join(event['committed'])}",
                              highlight=False, soft_wrap=True)

    return show


def show_distill(bar: Progress, config: LearningConfig) -> Any:
    """A bar for the transfer, added only when a specialist is distilled now (not reused)."""
    tasks: dict[str, Any] = {}

    def show(iteration: int, metrics: dict[str, float]) -> None:
        if not tasks:
            tasks["distill"] = bar.add_task("distill", total=config.distill.iterations, info="")
        bar.update(tasks["distill"], completed=iteration)

    return show


def register(app: typer.Typer) -> None:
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
        train_iters: int = typer.Option(None, "--train-iters", min=0, help="With --policy sac: SAC updates after each episode (default: the config's sac.train_iters)."),
        distill_iters: int = typer.Option(None, "--distill-iters", min=1, help="With --from-generalist and no specialist distilled for this design yet: transfer updates (default: the config's distill.iterations)."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the design sample, the policy and the resets."),
        max_steps: int = typer.Option(EPISODE_STEPS, "--max-steps", min=1, help="Truncate episodes after this many steps."),
        flush_every: int = typer.Option(10, "--flush-every", min=1, help="Episodes per committed batch file."),
        purpose: str = typer.Option(None, "--purpose", help="training or evaluation (default: evaluation with --policy specialist --deterministic, else training): evaluation episodes are stored but kept out of training unless asked for."),
        no_store: bool = typer.Option(False, "--no-store", help="Run the episodes and write nothing to the store (prints their returns)."),
        device: str = typer.Option("auto", "--device", help="With --policy sac: " + options.DeviceOption.help),
        threads: int = options.ThreadsOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Run a policy on a PyBullet robot (G, ξ) and commit its episodes to the store."""
        from sgmorph.collect import collect
        from sgmorph.morphology import find_family
        from sgmorph.policies import POLICIES, PolicyOptions, build_policy, policy_design

        options.check_choice(policy, POLICIES, "--policy")
        check_combinations(policy, {"--from-generalist": from_generalist, "--train-iters": train_iters is not None,
                                    "--model": model is not None, "--deterministic": deterministic,
                                    "--distill-iters": distill_iters is not None, "--device": device != "auto"})
        from sgmorph.store import PURPOSES

        if purpose is None:  # a stored controller measured without noise is an evaluation of its design
            purpose = "evaluation" if policy == "specialist" and deterministic else "training"
        options.check_choice(purpose, PURPOSES, "--purpose")
        if no_store and (video is not None or (policy == "sac" and save)):
            errors.usage_error("--no-store writes nothing: it cannot go with --video or --policy sac --save (give --no-save)")
        chosen_device = options.use_device(device) if policy == "sac" else None
        if policy != "random":  # a random policy runs no torch: no need to load it
            options.set_threads(threads)
        parsed = options.parse_design(design) if design is not None else None
        settings = PolicyOptions(model, deterministic, train_iters, from_generalist)

        def work() -> dict[str, Any]:
            import numpy as np

            from sgmorph.rl.specialist_policy import save_collected
            from sgmorph.sim.render import film_episode, video_path
            from sgmorph.store import Store

            root = options.store_path(store, write=not no_store)  # before any episode is simulated
            morph = find_family(env, Store(root)).morphology(morphology)
            if video is not None:
                video_path(video)  # a bad suffix fails before the episodes run
            st = Store(root, must_exist=policy == "specialist")
            chosen = policy_design(policy, st, morph, parsed, settings, seed)
            config = load_config(overrides=[f"distill.iterations={distill_iters}"] if distill_iters else [])
            columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn(),
                       TextColumn("{task.fields[info]}"))
            with output.progress(*columns, hidden=json_out) as bar:
                acting = build_policy(policy, st, morph, chosen, settings, config, seed, show_distill(bar, config),
                                      chosen_device)
                result = collect(None if no_store else Store(root), morph, chosen, episodes, acting, seed,
                                 progress=show_episodes(bar, episodes), flush_every=flush_every, max_steps=max_steps,
                                 purpose=purpose)
                if policy == "sac" and save:
                    result["model_id"] = save_collected(Store(root), acting, morph,  # type: ignore[arg-type]
                                                        np.asarray(result["design"]), config, result, seed)
                if video is not None and result["episode_ids"]:
                    film = bar.add_task("film", total=None, info="")
                    result["video"] = str(film_episode(Store(root), result["episode_ids"][-1], video,
                                                       lambda k, n: bar.update(film, completed=k, total=n)))
                return result

        result = errors.run(work)
        if chosen_device is not None:
            output.print_device(chosen_device)
        if json_out:
            output.print_json(result)
        else:
            for key, value in result.items():
                if key != "episode_ids":
                    output.console.print(f"{key}: {escape(fmt_value(value))}", highlight=False)
