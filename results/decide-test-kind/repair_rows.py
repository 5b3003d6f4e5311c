"""Rows written by the first kind-rule code put the grounding record in "kind", over the case's
kind; move it to "kind_of" and take the case's kind back from the row's key (split/scene/vocab/kind/text)."""
import json, sys
for path in sys.argv[1:]:
    rows = [json.loads(l) for l in open(path)]
    n = 0
    for r in rows:
        if isinstance(r.get("kind"), dict):
            r["kind_of"] = r["kind"]; r["kind"] = r["key"].split("/")[3]; n += 1
    open(path, "w").write("".join(json.dumps(r) + "\n" for r in rows))
    print(path, "repaired", n)
