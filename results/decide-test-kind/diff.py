"""Row by row, a test run against an earlier one (python results/decide-test-kind/diff.py OLD NEW):
every case whose decision changed, and whether grounding by kind decided it now."""
import json, sys


def load(path):
    return {r["key"]: r for r in map(json.loads, open(path)) if "key" in r}


old, new = load(sys.argv[1]), load(sys.argv[2])
for key, r in new.items():
    o = old.get(key)
    said = lambda x: x["object"] or ("none" if x["absent"] else None)
    if o is None or said(o) != said(r):
        how = f"by kind {r['kind_of']}" if r.get("kind_of") else "by use" if r.get("use") else "model"
        print(f"{r['kind']:10s} {r['text'][:55]!r:58s} {said(o) if o else '-'} -> {said(r)} "
              f"[{'right' if r['right'] else 'WRONG'}, truth {r['target']}] {how}")
kinds = [r for r in new.values() if r.get("kind_of")]
print(f"grounded by kind: {len(kinds)}, right {sum(r['right'] for r in kinds)}")
