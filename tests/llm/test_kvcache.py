"""The persistent prompt cache, with the REAL embedded model (this is about llama.cpp's state
files, so no fake): a hit gives the same greedy output as a cold run, a damaged entry is
detected and rebuilt, an entry made for another context size or model is never loaded, and the
folder stays within its bound."""
import json
import shutil

import pytest

from llmnav_local.llm.gguf import find_embedded_model
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.llm.llama.kvcache import PromptCache

SYSTEM = [{"role": "system", "content": "You are a robot in a kitchen with a fridge, a sink, a stove, a dining "
                                        "table and four chairs. Answer in one short sentence which object "
                                        "the person should go to, then stop."}]
ASK = SYSTEM + [{"role": "user", "content": "I am thirsty."}]


def load(cache_dir, n_ctx=512, path=None) -> LlamaModel:
    return LlamaModel.load(path or find_embedded_model(), n_ctx=n_ctx, n_threads=1,
                           cache=PromptCache(cache_dir) if cache_dir else None)


def forget(m: LlamaModel) -> None:
    """What a fresh process has: an empty context."""
    m._llama._ctx.kv_cache_clear()
    m._llama.n_tokens = 0


def answer(m: LlamaModel) -> str:
    return m.complete(m.format_chat(ASK), None, max_tokens=24).text


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    """One cold run with a fresh cache folder: (folder, primed info, output, model)."""
    folder = tmp_path_factory.mktemp("kv")
    m = load(folder)
    info = m.prime(SYSTEM)
    text = answer(m)
    yield folder, info, text, m
    m.close()


def entry_files(folder):
    kv = sorted(folder.glob("*.kv"))
    assert len(kv) == 1, kv
    return kv[0], kv[0].with_suffix(".json")


def test_a_cold_start_computes_and_saves_the_prefix(cold):
    folder, info, _, m = cold
    assert info["source"] == "computed" and info["saved"] and info["tokens"] >= 32
    kv, side = entry_files(folder)
    meta = json.loads(side.read_text())
    assert meta["n_tokens"] == info["tokens"] and meta["n_ctx"] == 512 and meta["bytes"] == kv.stat().st_size
    # the prefix is what every prompt starting with the system message begins with
    assert m.tokenize_prompt(m.format_chat(ASK))[: info["tokens"]] == m.prefix_tokens(SYSTEM)


def test_a_hit_gives_the_cold_runs_greedy_output(cold):
    folder, _, text, m = cold
    forget(m)
    info = m.prime(SYSTEM)
    assert info["source"] == "disk" and not info["saved"]
    assert answer(m) == text
    assert m.prime(SYSTEM)["source"] == "kept"  # already in the context: nothing to do
    # and the same as a model that never had a cache
    plain = load(None)
    try:
        assert plain.prime(SYSTEM)["source"] == "computed"
        assert answer(plain) == text
    finally:
        plain.close()


@pytest.mark.parametrize("damage", ["flip", "truncate", "side", "drop-side"])
def test_a_damaged_entry_is_detected_and_rebuilt(cold, damage):
    folder, _, text, m = cold
    kv, side = entry_files(folder)
    good = kv.read_bytes()
    if damage == "flip":
        data = bytearray(good)
        data[len(data) // 2] ^= 0xFF
        kv.write_bytes(bytes(data))
    elif damage == "truncate":
        kv.write_bytes(good[: len(good) // 3])
    elif damage == "side":
        side.write_text("{not json")
    else:
        side.unlink()
    forget(m)
    m.prompt_cache.notes.clear()
    info = m.prime(SYSTEM)
    assert info["source"] == "computed" and info["saved"]
    assert any("unusable" in note for note in m.prompt_cache.notes), m.prompt_cache.notes
    assert answer(m) == text
    assert entry_files(folder)[0].read_bytes() == good  # rebuilt as it was


def test_an_entry_for_another_context_size_is_never_loaded(cold, tmp_path):
    folder, info, _, m = cold
    kv, side = entry_files(folder)
    other = load(tmp_path, n_ctx=1024)
    try:
        fields = other.prompt_cache.key_fields({"stand-in": 1}, other._llama, other.prefix_tokens(SYSTEM))
        other._identity = fields["identity"]
        key = other.prompt_cache.key_of(fields)
        # plant the 512-context entry under the key the 1024-context model looks up
        shutil.copy(kv, tmp_path / f"{key}.kv")
        shutil.copy(side, tmp_path / f"{key}.json")
        got = other.prime(SYSTEM)
        assert got["source"] == "computed"
        assert any("another model, context or prompt" in n for n in other.prompt_cache.notes)
        assert json.loads((tmp_path / f"{key}.json").read_text())["n_ctx"] == 1024  # replaced by its own
    finally:
        other.close()


def test_an_entry_for_another_model_file_is_never_loaded(cold, tmp_path):
    folder, _, _, _ = cold
    copy = tmp_path / "copy.gguf"  # same bytes, another file: another identity (path, mtime)
    shutil.copy(find_embedded_model(), copy)
    shutil.copytree(folder, tmp_path / "kv")
    m2 = load(tmp_path / "kv", path=copy)
    try:
        assert m2.prime(SYSTEM)["source"] == "computed"
        assert len(list((tmp_path / "kv").glob("*.kv"))) == 2
    finally:
        m2.close()


def test_the_folder_is_bounded_least_recently_used_first(tmp_path):
    cache = PromptCache(tmp_path, max_bytes=2500)
    for i, age in enumerate([30, 10, 20]):
        (tmp_path / f"k{i}.kv").write_bytes(b"x" * 1000)
        (tmp_path / f"k{i}.json").write_text("{}")
        import os
        os.utime(tmp_path / f"k{i}.kv", (1e9 + age, 1e9 + age))
    dropped = cache.evict()
    assert dropped == ["k1"]  # the oldest use goes; the two newest fit
    assert sorted(e.key for e in cache.entries()) == ["k0", "k2"]
    assert cache.clear() == 2 and not list(tmp_path.iterdir())


# --- two levels: the part every room shares, then the room ----------------------------------

RULES = ("You are a robot. Answer in one short sentence which object the person should go to, then stop. "
         "Never name an object that is not listed. Say only the object's name. ") * 2
ROOMS = {"kitchen": "Room: kitchen. Objects: fridge, sink, stove, dining table.",
         "garage": "Room: garage. Objects: workbench, car, bicycle, shelves, freezer."}


def room(name: str) -> list[dict]:
    return [{"role": "system", "content": RULES + ROOMS[name]}]


def room_answer(m: LlamaModel, name: str) -> str:
    return m.complete(m.format_chat(room(name) + [{"role": "user", "content": "I am thirsty."}]), None,
                      max_tokens=12).text


def test_a_new_room_evaluates_only_its_own_tokens_after_the_shared_part(tmp_path):
    m = load(tmp_path)
    try:
        first = m.prime(room("kitchen"), shared=RULES)
        assert first["source"] == "computed" and first["shared_source"] == "computed" and first["saved"]
        assert 32 <= first["shared_tokens"] < first["tokens"] and first["evaluated"] == first["tokens"]
        assert len(list(tmp_path.glob("*.kv"))) == 2  # the shared part and the kitchen's whole prefix
        kitchen = room_answer(m, "kitchen")
        # another room in the same process: the shared part is still in the context
        second = m.prime(room("garage"), shared=RULES)
        assert second["shared_source"] == "kept" and second["evaluated"] == second["tokens"] - second["shared_tokens"]
        assert second["shared_tokens"] == first["shared_tokens"]
        garage = room_answer(m, "garage")
        # a fresh process (empty context) and a third room: the shared part comes from the disk
        forget(m)
        ROOMS["hall"] = "Room: hall. Objects: coat rack, door, mirror."
        third = m.prime(room("hall"), shared=RULES)
        assert third["shared_source"] == "disk" and third["evaluated"] == third["tokens"] - third["shared_tokens"]
        forget(m)
        assert m.prime(room("garage"), shared=RULES)["source"] == "disk"  # the whole garage prefix was saved
        assert room_answer(m, "garage") == garage
    finally:
        ROOMS.pop("hall", None)
        m.close()
    # the same greedy answers as a model with no cache, which evaluates both parts itself
    plain = load(None)
    try:
        info = plain.prime(room("garage"), shared=RULES)
        assert info["source"] == "computed" and info["shared_source"] == "computed"
        assert room_answer(plain, "garage") == garage
        plain.prime(room("kitchen"), shared=RULES)
        assert room_answer(plain, "kitchen") == kitchen
    finally:
        plain.close()


def test_a_shared_text_that_is_not_the_prompts_start_is_not_a_level(tmp_path):
    m = load(tmp_path)
    try:
        info = m.prime(room("kitchen"), shared="Something else entirely. " * 10)
        assert info["shared_tokens"] == 0 and info["shared_source"] is None and info["source"] == "computed"
        assert len(list(tmp_path.glob("*.kv"))) == 1
    finally:
        m.close()


def test_calibration_scores_are_kept_on_disk_for_the_next_process(tmp_path):
    options = [" fridge.", " sink.", " stove."]
    first = load(tmp_path)
    head = first.format_chat(SYSTEM + [{"role": "user", "content": "I need something."}]) + "Goal: the"
    try:
        scores = first.score_options_cached(head, options)
        assert first.cost.calls == 1
        assert first.score_options_cached(head, options) == scores and first.cost.calls == 1  # this process
    finally:
        first.close()
    files = list((tmp_path / "scores").glob("*.json"))
    assert len(files) == 1
    fresh = load(tmp_path)  # a new process: read from the disk, nothing scored
    try:
        assert fresh.score_options_cached(head, options) == scores and fresh.cost.calls == 0
        assert fresh.score_options_cached(head, options[:2]) == scores[:2] and fresh.cost.calls == 0  # each kept
        got = fresh.score_options_cached(head, [options[0], " lamp."])  # another shortlist: only the new one scored
        assert got[0] == scores[0] and fresh.cost.calls == 1 and fresh.cost.options == 1
        files[0].write_text('{"scores": [1, 2')  # damaged: scored again, not an error
        other = load(tmp_path)
        try:
            assert other.score_options_cached(head, options) == pytest.approx(scores, abs=1e-6)
            assert other.cost.calls == 1 and any("unreadable" in n for n in other.prompt_cache.notes)
        finally:
            other.close()
        assert PromptCache(tmp_path).clear() >= 0 and not list((tmp_path / "scores").glob("*.json"))
    finally:
        fresh.close()
