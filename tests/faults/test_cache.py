"""The KV prompt cache is optional: a folder that is a file, a read-only one, a full disk under it,
a process killed with SIGKILL while saving an entry, two processes filling the same entry. Each
gives at most one warning line, the run goes on, and no half-written entry is ever loaded.
The real embedded model (this is about llama.cpp's state files)."""
import subprocess
import sys
import textwrap

import pytest

from faultkit import BUG, cli, fill, mounted_tmpfs, one_line, tree

from llmnav_local.llm.gguf import find_embedded_model
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.llm.llama import kvcache
from llmnav_local.llm.llama.kvcache import PromptCache

SYSTEM = [{"role": "system", "content": "You are a robot in a bedroom with a bed, a wardrobe, a desk, a chair, a "
                                        "bookshelf and a lamp. Answer in one short sentence which object the "
                                        "person should go to, then stop."}]
N_CTX = 512
WARN_OFF = "warning: the KV prompt cache cannot be used ("
WARN_RO = "warning: the KV prompt cache cannot be written ("


@pytest.fixture(scope="module")
def model():
    m = LlamaModel.load(find_embedded_model(), n_ctx=N_CTX, n_threads=1)
    yield m
    m.close()


def prime(m: LlamaModel, cache: PromptCache | None) -> dict:
    """prime() as a fresh process with this cache does it: an empty context first."""
    m.prompt_cache = cache
    m._llama._ctx.kv_cache_clear()
    m._llama.n_tokens = 0
    return m.prime(SYSTEM)


def names(folder) -> set[str]:
    return {p.suffix for p in folder.iterdir()}


def test_a_cache_folder_that_is_a_file_is_one_warning_and_the_run_goes_on(tmp_path, model, capfd):
    f = tmp_path / "kv"
    f.write_text("not a folder\n")
    cache = PromptCache(f)
    info, again = prime(model, cache), prime(model, cache)
    err = capfd.readouterr().err
    assert one_line(err, "warning:") == (f"{WARN_OFF}{f} is a file, not a folder); going on without it (the system "
                                         "prompt is evaluated in this process, as with --no-cache)")
    assert info["source"] == again["source"] == "computed" and not info["saved"]
    assert f.read_text() == "not a folder\n"


def test_a_cache_folder_replaced_by_a_file_while_in_use(tmp_path, model, capfd):
    d = tmp_path / "kv"
    cache = PromptCache(d)
    assert prime(model, cache)["saved"]
    for p in d.iterdir():
        p.unlink()
    d.rmdir()
    d.write_text("x")  # a file where the folder was
    info = prime(model, cache)
    assert info["source"] == "computed" and not info["saved"]
    assert one_line(capfd.readouterr().err, "warning:").startswith(f"{WARN_OFF}{d} is a file, not a folder)")
    assert d.read_text() == "x"


def test_the_cli_with_a_cache_dir_that_is_a_file_warns_once_and_exits_as_usual(tmp_path):
    fake = [sys.executable, "-c", textwrap.dedent("""
        import sys
        from llmnav_local.llm import load
        from llmnav_local.llm.fakes import QueuedModel
        from llmnav_local.llm.llama.kvcache import PromptCache
        def fake_load(spec, cache_dir=None, cache=True, **kw):
            if cache:
                PromptCache(cache_dir)  # what load_model makes before llama.cpp
            return QueuedModel().enqueue("<get_husky_position>\\n</get_husky_position>")
        load.load_model = fake_load
        from llmnav_local.cli.app import main
        sys.argv[0] = "llmnav-local"
        main()
    """)]
    f = tmp_path / "kv"
    f.write_text("x")
    r = cli("run", "go to the bed", "--scene", "bedroom", "--reasoning", "off", "--max-steps", "1", "--out",
            tmp_path / "o", "--cache-dir", f, base=fake)
    assert r.returncode == 2, r.stdout + r.stderr  # 2: not arrived, the run itself went on
    assert one_line(r.stderr, "warning:").startswith(f"{WARN_OFF}{f} is a file, not a folder)")
    assert "error:" not in r.stdout + r.stderr and BUG not in r.stderr
    assert f.read_text() == "x" and len(list((tmp_path / "o").glob("transcript_*.jsonl"))) == 1


def test_a_read_only_cache_is_still_read_and_never_written(tmp_path, model, capfd):
    with mounted_tmpfs(tmp_path / "kv", size="64m") as d:
        assert prime(model, PromptCache(d))["saved"]
        subprocess.run(["mount", "-o", "remount,ro", str(d)], check=True)
        before = tree(d)
        capfd.readouterr()
        info = prime(model, PromptCache(d))
        assert info["source"] == "disk"  # the entry there still loads
        assert one_line(capfd.readouterr().err, "warning:") == (
            f"{WARN_RO}{d} is on a read-only file system); its entries are still read, no new ones saved")
        other = PromptCache(d)
        model.prompt_cache = other
        model._llama._ctx.kv_cache_clear()
        model._llama.n_tokens = 0
        info = model.prime(SYSTEM[:0] + [{"role": "system", "content": SYSTEM[0]["content"] + " Be brief."}])
        assert info["source"] == "computed" and not info["saved"]  # a new entry: computed, not saved
        assert tree(d) == before


def test_a_full_disk_under_the_cache_leaves_no_half_entry(tmp_path, model, capfd):
    with mounted_tmpfs(tmp_path / "kv", size="1m") as d:
        cache = PromptCache(d)
        filler = fill(d)
        info = prime(model, cache)
        assert info["source"] == "computed" and not info["saved"]
        assert one_line(capfd.readouterr().err, "warning:") == (
            f"{WARN_RO}the disk holding {d} is full); its entries are still read, no new ones saved")
        assert names(d) <= {".lock", filler.suffix}  # no .kv, no .json, no temporary file
        filler.unlink()
        assert not prime(model, cache)["saved"]  # said once; this process does not try again


CHILD = textwrap.dedent("""
    import os, sys, time
    from llmnav_local.llm.gguf import find_embedded_model
    from llmnav_local.llm.llama import LlamaModel, kvcache
    from llmnav_local.llm.llama.kvcache import PromptCache
    real = kvcache.llama_cpp.llama_state_save_file
    def half_then_hang(ctx, path, tokens, n):  # a save that is under way: half the file written
        ok = real(ctx, path, tokens, n)
        size = os.path.getsize(path)
        with open(path, "r+b") as f:
            f.truncate(size // 2)
        print("saving", flush=True)
        time.sleep(120)
        return ok
    kvcache.llama_cpp.llama_state_save_file = half_then_hang
    m = LlamaModel.load(find_embedded_model(), n_ctx=%d, n_threads=1, cache=PromptCache(sys.argv[1]))
    m.prime([{"role": "system", "content": %r}])
""" % (N_CTX, SYSTEM[0]["content"]))


def test_sigkill_during_a_cache_write_and_a_second_filler_of_the_same_entry(tmp_path, model, monkeypatch):
    d = tmp_path / "kv"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(d)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "saving"  # it holds the entry's lock, half of it written
        monkeypatch.setattr(kvcache, "LOCK_WAIT_S", 0.3)
        cache = PromptCache(d)
        info = prime(model, cache)  # the same entry, at the same time
        assert info["source"] == "computed" and not info["saved"]  # neither loaded nor written
        assert any("being written by another process; computing it here" in n for n in cache.notes), cache.notes
        assert any("being saved by another process; not saved here" in n for n in cache.notes), cache.notes
    finally:
        child.kill()  # SIGKILL in the middle of the write
        child.wait(timeout=30)
    left = sorted(p.name for p in d.iterdir())
    assert [n.rsplit(".", 1)[1] for n in left] == ["lock", f"tmp{child.pid}"]  # a half file, never renamed
    fresh = PromptCache(d)
    info = prime(model, fresh)
    assert info["source"] == "computed" and info["saved"]  # the half file was not taken for an entry
    assert sorted(p.suffix for p in d.iterdir()) == [".json", ".kv", ".lock"]  # the dead one's temp file swept
    assert prime(model, PromptCache(d))["source"] == "disk"
