"""A long bench holds its memory: PyBullet keeps every .bullet file the motion model restores from
(sim.motion_model.RECYCLE_FILES), so the model's client is rebuilt now and then; the trials'
records must not change for it. (The soak itself is `llmnav-local bench soak`; tests never time.)"""
from llmnav_local.bench.records import TIMING_FIELDS
from llmnav_local.bench.runner import run_bench
from llmnav_local.sim import motion_model


def strip(records):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records]


def test_recycling_the_motion_models_client_changes_no_record(tmp_path, monkeypatch):
    made = []
    real_recycle = motion_model.MotionModel._recycle

    def counted(self):
        made.append(self)
        real_recycle(self)

    plain = run_bench(tmp_path / "plain", scenes="bedroom", methods="conventional", trials=10, progress=False)
    monkeypatch.setattr(motion_model, "RECYCLE_FILES", 2)
    monkeypatch.setattr(motion_model.MotionModel, "_recycle", counted)
    often = run_bench(tmp_path / "often", scenes="bedroom", methods="conventional", trials=10, progress=False)
    assert len(made) >= 3  # rebuilt again and again during the run
    assert strip(often.records) == strip(plain.records)


def test_a_running_bench_holds_records_without_their_trajectories_and_the_file_keeps_them(tmp_path):
    import json

    run = run_bench(tmp_path / "b", scenes="bedroom", methods="conventional", trials=3, progress=False)
    on_disk = [json.loads(line) for line in run.records_path.read_text().splitlines()]
    assert len(run.records) == 3 and all(r["trajectory"] for r in on_disk)  # the file: every point kept
    assert all("trajectory" not in r for r in run.records)  # memory: flat over a long run
    assert run.records == [{k: v for k, v in r.items() if k != "trajectory"} for r in on_disk]
    again = run_bench(tmp_path / "b", scenes="bedroom", methods="conventional", trials=4, progress=False)
    assert again.resumed == 3 and all("trajectory" not in r for r in again.records)


def test_a_bench_gives_its_freed_heap_back_every_few_trials(tmp_path, monkeypatch):
    import platform

    from llmnav_local.bench import run_trial
    from llmnav_local.memory import release_free_memory

    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert release_free_memory() is True  # glibc's malloc_trim was found and called
    calls = []
    monkeypatch.setattr(run_trial, "TRIM_EVERY", 2)
    monkeypatch.setattr(run_trial, "release_free_memory", lambda: calls.append(1) or True)
    plain = run_bench(tmp_path / "a", scenes="bedroom", methods="conventional", trials=5, progress=False)
    assert len(calls) == 2  # after trials 2 and 4 of 5
    monkeypatch.setattr(run_trial, "TRIM_EVERY", 10 ** 6)
    never = run_bench(tmp_path / "b", scenes="bedroom", methods="conventional", trials=5, progress=False)
    assert len(calls) == 2 and strip(plain.records) == strip(never.records)  # records do not change for it


def test_giving_memory_back_frees_unreachable_cycles_first():
    """Garbage in reference cycles (matplotlib figures, PyBullet wrappers) waits for the cyclic
    collector's own schedule; release_free_memory frees it before trimming the heap."""
    import gc
    import weakref

    from llmnav_local.memory import release_free_memory

    class Node:
        pass

    gc.disable()
    try:
        a, b = Node(), Node()
        a.other, b.other = b, a
        a.payload = bytearray(1 << 20)
        gone = weakref.ref(a)
        del a, b
        assert gone() is not None  # a cycle: reference counting alone does not free it
        release_free_memory()
        assert gone() is None
    finally:
        gc.enable()
