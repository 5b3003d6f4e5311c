"""`llmnav-local cache`: the persistent KV prompt cache (list, clear) and `--profile`'s table."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import friendly

CacheDirOpt = Annotated[Optional[Path], typer.Option(
    "--cache-dir", help="Folder of the KV prompt cache (default: $LLMNAV_LOCAL_KV_DIR, else ~/.cache/llmnav-local/kv).")]
ThreadsOpt = Annotated[Optional[int], typer.Option(
    "--threads", help="llama.cpp threads for prompt evaluation and generation (default: the entry's n_threads, "
                      "else $LLMNAV_LOCAL_THREADS, else the cores other processes leave free).")]
NoCacheOpt = Annotated[bool, typer.Option(
    "--no-cache", help="Do not load or save the system prompt's KV state (every process starts cold).")]


def cache(
    clear: Annotated[bool, typer.Option("--clear", help="Delete every entry.")] = False,
    cache_dir: CacheDirOpt = None,
) -> None:
    """The KV prompt cache: the system prompt's state per model, so later processes start warm.

    Each entry is llama.cpp's own state file plus a side file with its key (model file identity, n_ctx, n_batch, sequences, llama-cpp-python version, prompt tokens) and checksum. A damaged or mismatched entry is recomputed, never loaded. Bounded by $LLMNAV_LOCAL_KV_MAX_MB (default 2048 MB), least recently used first.
    """
    from llmnav_local.llm.llama.kvcache import PromptCache

    store = PromptCache(cache_dir)
    if clear:
        n = store.clear()
        typer.echo(f"removed {n} entries from {store.dir}")
        return
    entries = store.entries()
    total = sum(e.bytes for e in entries)
    typer.echo(f"{store.dir}: {len(entries)} entries, {total / 1e6:.1f} MB (bound {store.max_bytes / 1e6:.0f} MB)")
    if entries:
        typer.echo(f"{'key':<14} {'model':<44} {'n_ctx':>6} {'tokens':>7} {'MB':>7}  last used")
    for e in entries:
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(e.last_used))
        typer.echo(f"{e.key[:12]:<14} {e.model[:44]:<44} {e.meta.get('n_ctx', '?'):>6} {e.n_tokens:>7} "
                   f"{e.bytes / 1e6:>7.1f}  {used}")


def print_profile(res, rates: dict | None) -> None:
    """Per turn: tokens evaluated, reused, generated and forced, model and tool seconds; the
    prefix warm-up; the model's raw rates measured in this process."""
    prime = res.prime
    typer.echo("\nprofile (per turn; 'evaluated' = prompt tokens not reused from the KV cache)")
    if prime:
        shared = ""
        if prime.get("shared_tokens"):
            shared = f" (the first {prime['shared_tokens']}, before the room, shared by every room"
            shared += f": {prime['shared_source']})" if prime.get("shared_source") else ")"
        typer.echo(f"  system prompt prefix: {prime['tokens']} tokens{shared}, {prime['source']}"
                   f"{' and saved' if prime.get('saved') else ''}, {prime.get('evaluated', 0)} evaluated here, "
                   f"{prime['seconds']:.2f} s")
    typer.echo(f"  {'turn':>4} {'tool':<20} {'prompt':>7} {'reused':>7} {'evaluated':>9} {'generated':>9} "
               f"{'forced':>7} {'model s':>8} {'tool s':>7}")
    for s in res.steps:
        tool = (s.call or {}).get("tool", "(no call)")
        typer.echo(f"  {s.index:>4} {tool:<20} {s.prompt_tokens:>7} {s.cached_tokens:>7} "
                   f"{s.prompt_tokens - s.cached_tokens:>9} {s.completion_tokens:>9} {s.forced_tokens:>7} "
                   f"{s.model_s:>8.2f} {s.tool_s:>7.2f}")
    model_s, tool_s = sum(s.model_s for s in res.steps), sum(s.tool_s for s in res.steps)
    typer.echo(f"  {'all':>4} {'':<20} {sum(s.prompt_tokens for s in res.steps):>7} "
               f"{sum(s.cached_tokens for s in res.steps):>7} "
               f"{sum(s.prompt_tokens - s.cached_tokens for s in res.steps):>9} "
               f"{sum(s.completion_tokens for s in res.steps):>9} {sum(s.forced_tokens for s in res.steps):>7} "
               f"{model_s:>8.2f} {tool_s:>7.2f}")
    for c in getattr(res, "decision_costs", []):
        goal = f"the {c['stated']}" if c.get("stated") else "all goals reached"
        if c.get("calls"):
            typer.echo(f"  goal decision (turn {c['turn']}, {goal}): {c['options']} options in {c['calls']} "
                       f"scorings ({c['scored']} scored to the end), {c['tokens']} tokens evaluated in "
                       f"{c['decodes']} decodes, {c['seconds']:.2f} s")
        else:
            typer.echo(f"  goal decision (turn {c['turn']}, {goal}): nothing to rank, {c['seconds']:.2f} s")
    if rates:
        typer.echo(f"  raw rates in this process: prompt {rates['prompt_tok_s']:.0f} tok/s, generation "
                   f"{rates['gen_tok_s']:.1f} tok/s (threads {rates['n_threads']}, batch threads "
                   f"{rates['n_threads_batch']})")
    if rates and rates.get("memory"):
        _print_memory(rates["memory"])


def _print_memory(notes: list[dict]) -> None:
    """The resident size (RSS) after each step of loading the model and now, with the peak."""
    from llmnav_local.llm.memory import rss_mb

    now = dict(rss_mb(), step="after the run")
    typer.echo(f"  memory (MB): {'step':<28} {'RSS':>8} {'added':>8} {'peak':>8}")
    last = None
    for n in [*notes, now]:
        added = "" if last is None or n["rss_mb"] is None else f"{n['rss_mb'] - last:+.0f}"
        typer.echo(f"               {n['step']:<28} {n['rss_mb'] or 0:>8.0f} {added:>8} {n['peak_mb'] or 0:>8.0f}")
        last = n["rss_mb"]


def profile_dict(res, rates: dict | None) -> dict:
    """The same numbers as JSON (written next to the transcript with --profile)."""
    return {"prime": res.prime, "rates": rates, "decisions": getattr(res, "decision_costs", []),
            "steps": [{"index": s.index, "tool": (s.call or {}).get("tool"), "prompt_tokens": s.prompt_tokens,
                       "cached_tokens": s.cached_tokens, "completion_tokens": s.completion_tokens,
                       "forced_tokens": s.forced_tokens, "model_s": round(s.model_s, 4), "tool_s": round(s.tool_s, 4)}
                      for s in res.steps]}


def register(app: typer.Typer) -> None:
    app.command()(friendly(cache))
