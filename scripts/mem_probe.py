"""Does a bench run leave anything behind? Runs benches of 100, 300 and 600 kitchen trials one after the
other in one process and prints RSS and what is still alive after each (worlds, motion models,
reference planners found by gc; the A* tree cache). Used for the soak figures in docs/design.md.

    .venv/bin/python scripts/mem_probe.py
"""
import gc
import pickle
import tempfile
from pathlib import Path
from llmnav_local.bench.runner import run_bench
def rss():
    for l in open('/proc/self/status'):
        if l.startswith('VmRSS'): return int(l.split()[1])/1024
def probe(tag):
    gc.collect()
    out = {"rss": round(rss())}
    from llmnav_local.bench import reference
    out["graphs"] = len(reference._GRAPHS)
    from llmnav_local.robotics import costgrid
    out["trees"] = len(costgrid._CACHE.trees)
    for o in gc.get_objects():
        t = type(o).__name__
        if t == "ReferencePlanner":
            out["ref_memo_kb"] = out.get("ref_memo_kb", 0) + (len(pickle.dumps(o._free_memo)) + len(pickle.dumps(o._vis_memo)))//1024
        elif t == "MotionModel":
            out["mm_cache_n"] = out.get("mm_cache_n", 0) + len(o._cache)
            out["mm_cache_kb"] = out.get("mm_cache_kb", 0) + len(pickle.dumps(o._cache))//1024
        elif t == "World":
            out["worlds"] = out.get("worlds", 0) + 1
    print(tag, out, flush=True)
d = Path(tempfile.mkdtemp())
probe("start")
for i, n in enumerate((100, 300, 600)):
    run_bench(d / f"r{i}", scenes=["kitchen"], trials=n, progress=False)
    probe(f"after {n} (fresh out, same scene)")
