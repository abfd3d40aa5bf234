"""The search loop (the paper's Algorithm 1): sample, train concurrently, feed back,
select, evaluate; :func:`run_search` and :func:`resume`.

For each of ``iterations`` rounds the LLM is asked for ``samples`` answers. Every
answer is checked (the candidate's code only ever executes in child processes); an
invalid answer is answered with its rejection reason in the same dialogue, at most
``max_retries_per_slot`` times, and a slot that never yields a valid pair is
recorded as ``invalid`` while the iteration goes on with fewer candidates. The valid
candidates train concurrently for ``n_small`` steps on the executor; their scores
and per-dimension Lipschitz constants fill the chain-of-thought analysis prompt,
whose answer, with the whole history, makes the next iteration's prompt. The best
candidate over all iterations and the plain baseline are then trained for
``n_final`` steps on each of ``seeds``. What differs between LESR and the
EUREKA-style baseline is the method object (:mod:`lesr_torchrl.search.methods`).

Everything lands in the run directory as it completes (the layout and the atomic
writes are :mod:`lesr_torchrl.rundir`'s). :func:`resume` continues an interrupted
run: answered LLM requests are replayed from the transcript and a candidate whose
``result.json`` exists is not retrained, so the run ends as an uninterrupted one
with the same seeds would.

Iterations and samples are numbered from 0 in the directory names and in
the requests' :class:`~lesr_torchrl.llm.base.RequestContext`.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lesr_torchrl import rundir
from lesr_torchrl.checkpoint import remove_checkpoint
from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.executors import make_executor
from lesr_torchrl.jobs import TrainJob, run_jobs
from lesr_torchrl.records import CheckRecord
from lesr_torchrl.results import CandidateRecord
from lesr_torchrl.search.config import (
    SearchConfig,
    check_llm,
    read_run_config,
    train_config_fields,
    training_limit_s,
    validate,
)
from lesr_torchrl.search.feedback import monitor_mode, visible_feedback
from lesr_torchrl.search.methods import make_method
from lesr_torchrl.search.progress import ProgressHook, ProgressView
from lesr_torchrl.search.schedules import make_schedule
from lesr_torchrl.search.selection import final_summary, search_steps, select_best
from lesr_torchrl.search.trainings import prior_curve, trained, with_checkpoint

if TYPE_CHECKING:
    from lesr_torchrl.llm.base import RequestContext

__all__ = ["resume", "run_search"]

# Seconds a worker gets past --candidate-timeout (start-up, the final evaluation)
# before the executor kills it.
_TIMEOUT_GRACE_S = 120.0

_log = logging.getLogger(__name__)


def run_search(config: SearchConfig, *, on_progress: ProgressHook | None = None) -> Path:
    """Run a whole search in a new run directory and return the directory.

    Args:
        config: the search's settings.
        on_progress: also called with ``(key, info)`` for every training event
            (``key`` is ``"iter_0/cand_1"`` or ``"final/best_seed0"``; ``info`` holds
            ``event="started"`` with the worker's ``pid``, then the trainer's
            progress dicts), besides the live view.

    The local executor spawns its workers, so a script calling this must guard its
    entry point with ``if __name__ == "__main__":`` (as for any spawned process).

    Examples:
        >>> cfg = SearchConfig.from_preset("smoke", llm="offline")  # doctest: +SKIP
        >>> run_dir = run_search(cfg)  # doctest: +SKIP
        >>> (run_dir / "final" / "summary.json").exists()  # doctest: +SKIP
        True
    """
    if config.llm is None:
        from lesr_torchrl.llm import default_llm_spec

        config = dataclasses.replace(config, llm=default_llm_spec())
    # Before the run directory exists: a typo, a missing key or SDK leaves nothing behind.
    validate(config)
    check_llm(config)
    if config.llm == "offline":
        _log.info(
            "the offline proposer writes the code: no LLM is used (set ANTHROPIC_API_KEY "
            "or pass --llm for one)"
        )
    run_dir = rundir.new_run_dir(config.out, config.runs_root, config.task)
    meta = {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "argv": sys.argv,
    }
    config_dict = config.to_dict()
    config_dict["out"] = str(run_dir)
    # Absolute, so that a resume from another directory finds them.
    config_dict["task_files"] = [str(Path(p).resolve()) for p in config.task_files]
    rundir.write_json(run_dir / rundir.CONFIG, {**config_dict, "_meta": meta})
    _run_noting_resume(
        run_dir,
        lambda: _Search(
            run_dir, SearchConfig.from_dict(config_dict), resuming=False, hook=on_progress
        ),
    )
    return run_dir


def resume(
    run_dir: str | os.PathLike[str],
    *,
    on_progress: ProgressHook | None = None,
    llm: str | None = None,
    llm_options: dict[str, Any] | None = None,
) -> Path:
    """Finish an interrupted run in place.

    Answered LLM requests are replayed from ``llm_transcript.jsonl`` (requests past
    the transcript go to the run's LLM), a candidate or final training whose
    ``result.json`` exists is not repeated.

    Args:
        run_dir: the run directory to continue.
        on_progress: as in :func:`run_search`.
        llm: another LLM spec for the requests the transcript does not hold (the
            recorded answers are still replayed, matched on their prompts); the
            change is recorded in ``events.jsonl``. ``None``: the run's own.
        llm_options: options of that backend (``model``, ``base_url``, ...), on top
            of the run's.

    Raises:
        FileNotFoundError: ``run_dir`` holds no ``config.json``.
        ValueError: its ``config.json`` is not a run's configuration.

    Examples:
        >>> resume("runs/Swimmer-v5-20261214-101500")  # doctest: +SKIP
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    changed = llm is not None or bool(llm_options)
    if changed:
        recorded = config.llm
        config.llm = llm or config.llm
        config.llm_options = {**config.llm_options, **(llm_options or {})}
        check_llm(config)
        rundir.append_event(
            run_dir,
            {
                "event": "llm_changed",
                "from": recorded,
                "to": config.llm,
                "options": {k: v for k, v in (llm_options or {}).items() if k != "api_key"},
            },
        )
    validate(config)
    _run_noting_resume(
        run_dir,
        lambda: _Search(
            run_dir, config, resuming=True, hook=on_progress, prompt_only_replay=changed
        ),
    )
    return run_dir


def _run_noting_resume(run_dir: Path, make: Callable[[], _Search]) -> None:
    try:
        make().run()
    except BaseException as err:  # Ctrl-C, an LLM outage: tell how to go on
        err.add_note(
            f"the run so far is kept in {run_dir}; continue it with: lesr run --resume {run_dir}"
        )
        raise


@dataclass
class _Slot:
    """One of the K answers of an iteration, through its retries."""

    sample: int
    messages: list[dict[str, str]]
    answers: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    verdict: Any = None  # the accepted Verdict
    done: bool = False


class _Search:
    def __init__(
        self,
        run_dir: Path,
        config: SearchConfig,
        *,
        resuming: bool,
        hook: ProgressHook | None,
        prompt_only_replay: bool = False,
    ) -> None:
        from lesr_torchrl.tasks import get_task

        self.run_dir = run_dir
        self.config = config  # validated by run_search / resume
        self.method = make_method(config)
        self.schedule = make_schedule(config)
        self.task = get_task(config.task)
        self.K, self.I = config.effective_counts()
        self.hook = hook
        self.llm = self._make_llm(resuming, prompt_only_replay)
        # Per-training wall-clock limits go to map() (see _run_jobs).
        self.executor = make_executor(
            config.executor,
            max_workers=config.max_workers,
            heartbeat_s=config.heartbeat_timeout_s,
            memory_mb=config.worker_memory_mb * 1.25,
            ray_address=config.ray_address,
            num_cpus=config.num_cpus,
            num_gpus=config.gpus_per_training(),
        )
        self.weight = self.method.intrinsic_weight(self.task)
        self._train_fields = train_config_fields()

    def _make_llm(self, resuming: bool, prompt_only_replay: bool):
        from lesr_torchrl.llm import make_llm
        from lesr_torchrl.llm.replay import ReplayThenLive

        transcript = self.run_dir / rundir.TRANSCRIPT
        spec = self.config.llm or "offline"
        options = self.config.llm_options
        writer = self.method.offline_llm(transcript, options) if spec == "offline" else None
        if writer is not None:
            if resuming and transcript.exists():
                return ReplayThenLive(transcript, writer, prompt_only=prompt_only_replay)
            return writer
        if prompt_only_replay and transcript.exists():
            # Another backend than the one that answered: replay on the prompts alone.
            live = make_llm(spec, transcript=transcript, **options)
            return ReplayThenLive(transcript, live, prompt_only=True)
        # resume=True: requests the transcript holds are answered from it, only
        # new ones reach the backend (which appends them to the same file).
        return make_llm(spec, transcript=transcript, resume=resuming, **options)

    # ------------------------------------------------------------------ the loop

    def run(self) -> None:
        with ProgressView(self.hook) as view:
            history: list[dict[str, Any]] = []
            everything: list[CandidateRecord] = []
            for it in range(self.I):
                prompt = self._prompt(it, history, everything)
                view.stage(f"iteration {it + 1}/{self.I}: asking the LLM for {self.K} answers")
                slots = self._propose(it, prompt, everything)
                verb = self.schedule.verb
                view.stage(f"iteration {it + 1}/{self.I}: {verb} {self._n_valid(slots)} candidates")
                candidates = self._train_iteration(it, slots, view)
                everything.extend(candidates)
                # The last iteration's analysis would feed no prompt: not asked.
                if it < self.I - 1 and self.method.analyses:
                    view.stage(f"iteration {it + 1}/{self.I}: feedback analysis")
                    suggestion = self._analysis(it, candidates)
                    codes = [
                        {
                            "code": c.code,
                            "score": c.score,
                            "status": c.status,
                            "steps": c.steps,
                            "budget": c.budget,
                            "stopped_by": c.stopped_by,
                        }
                        for c in candidates
                        if c.code
                    ]
                    history.append({"iteration": it, "codes": codes, "suggestion": suggestion})
            best = select_best(self.run_dir, everything, self.schedule, self.config.n_small)
            view.stage("final evaluation: best pair and baseline")
            self._final(best, view)
        from lesr_torchrl.report import write_report

        try:
            write_report(self.run_dir)
        except Exception:  # the run's results are on disk; a plot must not lose them
            _log.exception("writing the report of %s failed; rerun `lesr report`", self.run_dir)

    # -------------------------------------------------------------------- prompts

    def _prompt(self, it: int, history: list[dict], everything: list[CandidateRecord]) -> str:
        text = self.method.prompt(self.task, it, history, everything)
        reflection = self.method.reflection(it, text)
        if reflection is not None:
            rundir.write_text(
                rundir.iteration_dir(self.run_dir, it - 1) / rundir.FEEDBACK, reflection
            )
        return text

    def _analysis(self, it: int, candidates: list[CandidateRecord]) -> str:
        from lesr_torchrl import prompts
        from lesr_torchrl.llm.base import Request

        records = [c.to_dict() for c in candidates]
        text = prompts.analysis_prompt(self.task, records, feedback=self.config.feedback)
        request = Request(
            messages=({"role": "user", "content": text},),
            context=self._context(it, -1, "analysis", candidates),
        )
        answer = self.llm.complete(request).text
        rundir.write_text(
            rundir.iteration_dir(self.run_dir, it) / rundir.FEEDBACK,
            f"# Iteration {it}: feedback analysis\n\n## Prompt\n\n{text}\n\n## Answer\n\n{answer}\n",
        )
        return answer

    def _context(
        self, it: int, sample: int, kind: str, feedback: list[CandidateRecord], error: str = ""
    ) -> RequestContext:
        from lesr_torchrl.llm.base import RequestContext

        shown = visible_feedback([c.to_dict() for c in feedback], self.config.feedback)
        return RequestContext(
            kind=kind,
            iteration=it,
            sample=sample,
            task_id=self.task.id,
            task=self.task.to_dict(),  # plain values: requests cross processes
            method=self.method.name,
            error=error,
            feedback=tuple(shown),
            feedback_mode=self.config.feedback,
        )

    # ----------------------------------------------------------------- proposals

    def _propose(self, it: int, prompt: str, everything: list[CandidateRecord]) -> list[_Slot]:
        """K answers, each checked; a rejected one is asked again with its reason."""
        from lesr_torchrl.llm.base import Request

        # What the offline proposer reads: the last iteration's candidates.
        last_round = [c for c in everything if c.iteration == it - 1]
        slots = [_Slot(k, [{"role": "user", "content": prompt}]) for k in range(self.K)]
        for attempt in range(1 + self.config.max_retries_per_slot):
            todo = [s for s in slots if not s.done]
            if not todo:
                break
            kind = "propose" if attempt == 0 else "retry"
            requests = [
                Request(
                    messages=tuple(dict(m) for m in s.messages),
                    context=self._context(
                        it, s.sample, kind, last_round, s.reasons[-1] if s.reasons else ""
                    ),
                )
                for s in todo
            ]
            completions = self.llm.complete_many(requests)
            verdicts = self._check_all([c.text for c in completions])
            for slot, completion, verdict in zip(todo, completions, verdicts, strict=True):
                slot.answers.append(completion.text)
                slot.messages.append({"role": "assistant", "content": completion.text})
                if verdict.accepted:
                    slot.verdict = verdict
                    slot.done = True
                    continue
                slot.reasons.append(verdict.reason)
                retry = self.method.retry_prompt(self.task, completion.text, verdict.reason)
                slot.messages.append({"role": "user", "content": retry})
        for slot in slots:
            self._write_slot(it, slot)
        return slots

    def _check_all(self, answers: list[str]) -> list[Any]:
        # One after the other: each check validates in its own child process, and
        # CPython 3.11's ast.parse is not safe to run from several threads at once
        # (SystemError "AST constructor recursion depth").
        timeout = self.config.check_timeout_s
        return [self.method.check(answer, self.task, timeout_s=timeout) for answer in answers]

    def _write_slot(self, it: int, slot: _Slot) -> None:
        d = rundir.candidate_dir(self.run_dir, it, slot.sample)
        parts = [f"# Iteration {it}, sample {slot.sample}\n"]
        for n, answer in enumerate(slot.answers):
            parts.append(f"\n## Answer {n + 1}\n\n{answer}\n")
            if n < len(slot.reasons):
                parts.append(f"\n### Rejected\n\n{slot.reasons[n]}\n")
        rundir.write_text(d / rundir.RESPONSE, "".join(parts))
        checked = slot.verdict.checked if slot.verdict is not None else None
        if checked is not None:
            rundir.write_text(d / rundir.CODE, checked.code)
        rundir.write_check(
            d,
            CheckRecord(
                accepted=slot.done,
                attempts=len(slot.answers),
                reasons=list(slot.reasons),
                checked=checked,
            ),
        )

    @staticmethod
    def _n_valid(slots: list[_Slot]) -> int:
        return sum(s.done for s in slots)

    # ------------------------------------------------------------------ training

    def _train_job(
        self, checked: CheckedCode | None, *, steps: int, seed: int, mode: str
    ) -> TrainJob:
        cfg = dict(self.config.train_overrides)
        cfg.setdefault("device", self.config.device)
        cfg.setdefault("precision", self.config.precision)
        cfg.update(
            steps=steps,
            seed=seed,
            algo=self.config.algo,
            mode=mode,
            intrinsic_weight=self.weight,
            lipschitz_mode=monitor_mode(self.config.feedback),
        )
        limit = training_limit_s(steps, self.config.candidate_timeout_s)
        if limit is not None:
            # The trainer stops itself at the limit and keeps its partial result;
            # the executor kills it only if that fails (see _TIMEOUT_GRACE_S).
            cfg.setdefault("time_limit_s", limit)
        cfg.setdefault("memory_limit_mb", self.config.worker_memory_mb)
        return TrainJob(
            task=self.task.id,
            config={k: v for k, v in cfg.items() if k in self._train_fields},
            checked=checked,
            task_files=tuple(self.config.task_files),
            task_def=self.task.to_dict(),
            # EUREKA's feedback: statistics of each reward component, computed in
            # the worker since they run the generated code.
            reward_components=self.method.reward_components and checked is not None,
        )

    def _checkpointed(self, key: str, d: Path, job: TrainJob) -> TrainJob:
        return with_checkpoint(job, key, d, self.run_dir.name, self.config.checkpoint_dir)

    def _run_jobs(self, jobs: dict[str, tuple[Path, TrainJob]], view: ProgressView) -> None:
        """Train every job whose result.json is missing (or, for a rung of a race, has
        not reached the rung's ``stop_at``); write each as it ends."""
        todo = [(key, d, job) for key, (d, job) in jobs.items() if not trained(d, job)]
        if not todo:
            return
        keys = [key for key, _, _ in todo]
        for key, _, job in todo:
            event = {"event": "train_start", "key": key}
            if job.stop_at is not None:
                event["stop_at"] = job.stop_at
            rundir.append_event(self.run_dir, event)
            view.add(key, int(job.stop_at or job.config.get("steps", 0)))

        def on_progress(index: int, info: dict[str, Any]) -> None:
            if info.get("event") == "retry":  # a worker killed from outside: again
                event = {"event": "train_retry", "key": keys[index]}
                event.update({k: info.get(k) for k in ("attempt", "resumed_from", "error")})
                rundir.append_event(self.run_dir, event)
            if "eval" not in info:  # run_jobs keeps the curve
                view.update(keys[index], info)

        timeouts = []
        for _, _, job in todo:
            limit = job.config.get("time_limit_s")
            timeouts.append(None if limit is None else limit + _TIMEOUT_GRACE_S)
        results = run_jobs(
            self.executor,
            [job for _, _, job in todo],
            on_progress=on_progress,
            timeouts=timeouts,
            # a continued training's curve starts with the curve of its rungs before
            prior_curves=[prior_curve(d, job) for _, d, job in todo],
            retries=self.config.candidate_retries,
        )
        for index, result in results:
            key, d, job = todo[index]
            rundir.write_result(d, result)
            if job.checkpoint and (job.stop_at is None or result.status != "ok"):
                remove_checkpoint(job.checkpoint)  # its result is its last word
            rundir.append_event(
                self.run_dir,
                {"event": "train_end", "key": key, "status": result.status, "score": result.score},
            )
            view.done(key, result)

    def _train_iteration(
        self, it: int, slots: list[_Slot], view: ProgressView
    ) -> list[CandidateRecord]:
        jobs = {}
        for slot in slots:
            if slot.done:
                job = self._train_job(
                    slot.verdict.checked,
                    steps=self.config.n_small,
                    seed=self.config.search_seed,
                    mode=self.method.mode,
                )
                d = rundir.candidate_dir(self.run_dir, it, slot.sample)
                key = rundir.candidate_key(it, slot.sample)
                jobs[key] = (d, self._checkpointed(key, d, job))
        self.schedule.train(
            rundir.iteration_dir(self.run_dir, it),
            jobs,
            lambda todo: self._run_jobs(todo, view),
            lambda text: view.stage(f"iteration {it + 1}/{self.I}: {text}"),
        )
        return [self._candidate_record(it, slot) for slot in slots]

    def _candidate_record(self, it: int, slot: _Slot) -> CandidateRecord:
        """What the analysis prompt and the selection read about one candidate."""
        record = CandidateRecord(
            iteration=it,
            sample=slot.sample,
            error=slot.reasons[-1] if slot.reasons else "",
            source_dim=self.task.source_dim,
            budget=self.config.n_small,
        )
        if slot.done:
            checked = slot.verdict.checked
            result = rundir.read_result(rundir.candidate_dir(self.run_dir, it, slot.sample))
            short = result.status == "ok" and 0 < result.steps < self.config.n_small
            return dataclasses.replace(
                record,
                code=checked.code,
                score=result.score,
                status=result.status,
                error=result.error,
                lipschitz=list(result.lipschitz),
                lipschitz_names=list(result.lipschitz_names),
                source_dim=result.lipschitz_source_dim or self.task.source_dim,
                n_features=checked.n_features,
                spectral_norm=result.spectral_norm,
                episode_stats=result.episode_stats,
                components=result.episode_stats.get("reward_components", {}),
                steps=int(result.steps),
                stopped_by=self.schedule.stopped_by if short else "",
            )
        if slot.answers:
            from lesr_torchrl.codegen import extract_code

            try:
                return dataclasses.replace(record, code=extract_code(slot.answers[-1]))
            except Exception:  # no code block at all: the error says so
                pass
        return record

    # ---------------------------------------------------------- selection, final

    def _final(self, best: CandidateRecord | None, view: ProgressView) -> None:
        jobs = {}
        checked = None
        if best is not None:
            d = rundir.candidate_dir(self.run_dir, best.iteration, best.sample)
            checked = rundir.read_check(d).checked
        n_final = self.config.n_final
        searched = search_steps(self.run_dir)
        baseline_steps = self._baseline_steps(searched)
        for seed in self.config.seeds:
            if checked is not None:
                job = self._train_job(
                    checked, steps=n_final, seed=seed, mode=self.method.final_mode
                )
                key = rundir.final_key("best", seed)
                d = rundir.final_run_dir(self.run_dir, "best", seed)
                jobs[key] = (d, self._checkpointed(key, d, job))
            job = self._train_job(None, steps=baseline_steps, seed=seed, mode="baseline")
            key = rundir.final_key("baseline", seed)
            d = rundir.final_run_dir(self.run_dir, "baseline", seed)
            jobs[key] = (d, self._checkpointed(key, d, job))
        self._run_jobs(jobs, view)
        cfg = self.config
        summary = final_summary(
            self.run_dir,
            task_id=self.task.id,
            metric=self.task.metric,
            seeds=cfg.seeds,
            n_final=cfg.n_final,
            final_budget=cfg.final_budget,
            algo=cfg.algo,
            method=self.method.name,
            have_best=best is not None,
            search_steps=searched,
            baseline_steps=baseline_steps,
        )
        rundir.write_final(self.run_dir, summary)

    def _baseline_steps(self, search_steps: int) -> int:
        """The baseline's steps per seed: ``n_final``, or with ``final_budget="equal"``
        the search's steps plus ``n_final`` (the compute LESR spent for its result)."""
        if self.config.final_budget == "equal":
            return search_steps + self.config.n_final
        return self.config.n_final
