#!/usr/bin/env python3
"""Regenerate the crate dependency graph in docs/architecture.md from the
Cargo.toml files (run from the repo root: python3 tools/crate_graph.py)."""
import re
import tomllib
from pathlib import Path

root = Path(__file__).resolve().parent.parent
ws = tomllib.loads((root / "Cargo.toml").read_text())
members = ws["workspace"]["members"]
dirs = {m.split("/")[-1]: m for m in members}
names = {("system-tests" if d == "tests" else d): m for d, m in dirs.items()}
known = set(dirs) | {"spinnaker-link", "map-store", "spiking-core"}
rows, edges = [], []
for name, m in names.items():
    t = tomllib.loads((root / m / "Cargo.toml").read_text())
    deps = [d for d in t.get("dependencies", {}) if d in known]
    dev = [d for d in t.get("dev-dependencies", {}) if d in known and d not in deps]
    kind = "tests" if m == "tests" else m.split("/")[0].rstrip("s").replace("service", "service")
    kind = {"shared": "shared", "service": "service"}.get(kind, kind)
    rows.append((name, kind, deps, dev))
    edges += [f"  {name} --> {d}" for d in deps] + [f"  {name} -.-> {d}" for d in dev]
mermaid = "```mermaid\ngraph TD\n" + "\n".join(edges) + "\n```\n"
table = "| crate | kind | internal dependencies | dev-only |\n|---|---|---|---|\n" + "".join(
    f"| `{n}` | {k} | {', '.join(d) or '—'} | {', '.join(v)} |\n" for n, k, d, v in rows
)
doc = root / "docs/architecture.md"
s = doc.read_text()
s = re.sub(r"```mermaid\ngraph TD\n.*?```\n", lambda _: mermaid, s, count=1, flags=re.S)
s = re.sub(r"\| crate \| kind \| internal dependencies \| dev-only \|\n(\|.*\|\n)+", lambda _: table, s, count=1)
doc.write_text(s)
print(f"{len(rows)} crates, {len(edges)} edges")
