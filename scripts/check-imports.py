#!/usr/bin/env python3
"""Import circles between the files of each crate: lists every pair of source files that use
each other (A names an item of B and B one of A), following `pub use` re-exports to the file
that defines the item; `mod` declarations are not uses.

    python3 scripts/check-imports.py [CRATE_DIR ...]   (default: every crate under crates/)

Exits 1 when a pair is found, so CI can hold a crate to none. Reads the sources as text (paths in
`use` lines and `crate::` / `super::` / `self::` paths in code); macros and glob imports are
followed as far as their paths are written out."""

import re
import sys
from pathlib import Path

USE = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?use\s+([^;]+);", re.S | re.M)
INLINE = re.compile(r"(?<![\w:])(\w+(?:::\w+)+)")


def module_files(src: Path, skip: Path = None) -> dict:
    """Module path (tuple) -> file, for the root (lib.rs / main.rs) and every file below, but
    not below `skip` (a binary's own tree, checked as a crate of its own)."""
    mods = {}
    for f in src.rglob("*.rs"):
        if skip and skip in f.parents:
            continue
        rel = f.relative_to(src).with_suffix("").parts
        if rel[-1] == "main" and (f.parent / "lib.rs").exists():
            # The binary beside a library: a crate root of its own, using the library by name.
            continue
        if rel[-1] in ("mod", "lib", "main"):
            rel = rel[:-1]
        mods[tuple(rel)] = f
    return mods


def roots(crate: Path) -> list:
    """(name, source folder, folder to skip) of the library or main binary and of every binary
    with a folder of its own under src/bin/."""
    src = crate / "src"
    out = [(crate.name, src, src / "bin")]
    for b in sorted((src / "bin").glob("*/main.rs")) if (src / "bin").is_dir() else []:
        out.append((f"{crate.name} ({b.parent.name})", b.parent, None))
    return out


def without_tests(text: str) -> str:
    """The file without its inline `#[cfg(test)] mod tests { ... }` (uses of the tests are not
    part of the module graph; their `super` is the file itself) and without comments."""
    i = text.find("#[cfg(test)]\nmod tests {")
    text = text if i < 0 else text[:i]
    # Comments (doc links included) name items without importing them.
    return re.sub(r"//[^\n]*", "", text)


def split(s: str) -> list:
    """Splits at the commas outside braces."""
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    return [p for p in parts + [cur] if p]


def expand(tree: str) -> list:
    """`a::{b, c::{d, e as f}, self}` -> [a::b, a::c::d, a::c::e, a]."""
    tree = re.sub(r"\s+as\s+\w+", "", tree)
    tree = re.sub(r"\s+", "", tree)

    def walk(s: str) -> list:
        if "{" not in s:
            return [s]
        head, _, rest = s.partition("{")
        return [head + q for part in split(rest[: rest.rfind("}")]) for q in walk(part)]

    return [re.sub(r"::self$", "", p) for p in walk(tree)]


def absolute(path: str, here: tuple) -> tuple:
    """The path from the crate root of `path` as written in module `here`."""
    parts = path.split("::")
    if parts[0] == "crate":
        return tuple(parts[1:])
    base = list(here)
    while parts and parts[0] in ("super", "self"):
        if parts.pop(0) == "super":
            base = base[:-1]
    return tuple(base + parts)


def main() -> int:
    crates = [Path(a) for a in sys.argv[1:]] or sorted(p.parent for p in Path("crates").glob("*/Cargo.toml"))
    found = 0
    for crate in crates:
        if (crate / "src").is_dir():
            found += check(roots(crate), crate)
    return 1 if found else 0


def check(crate_roots: list, crate: Path) -> int:
    found = 0
    for name, src, skip in crate_roots:
        mods = module_files(src, skip)
        text = {m: without_tests(f.read_text()) for m, f in mods.items()}
        # Re-exports: (module, name) -> absolute path of what it names.
        reexports = {}
        for m, t in text.items():
            for u in USE.finditer(t):
                if u.group(1):
                    for p in expand(u.group(3)):
                        target = absolute(p, m)
                        reexports[(m, target[-1])] = target

        def owner(path: tuple, seen=()) -> tuple:
            """The module file that defines what `path` names."""
            for k in range(len(path), 0, -1):
                if path[:k] in mods:
                    m, rest = path[:k], path[k:]
                    if rest and (m, rest[0]) in reexports and path not in seen:
                        return owner(reexports[(m, rest[0])] + rest[1:], seen + (path,))
                    return m
            return ()

        uses = {}
        for m, t in text.items():
            used = set()
            paths = [p for u in USE.finditer(t) for p in expand(u.group(3))]
            paths += INLINE.findall(t)
            for p in paths:
                first = p.split("::")[0]
                if first not in ("crate", "super", "self") and (tuple(m) + (first,)) in mods:
                    p = "self::" + p
                elif first not in ("crate", "super", "self"):
                    continue
                o = owner(absolute(p, m))
                if o and o != m:
                    used.add(o)
            uses[m] = used
        pairs = sorted({tuple(sorted((a, b))) for a, ts in uses.items() for b in ts if a in uses.get(b, ())})
        for a, b in pairs:
            print(f"{name}: {mods[a].relative_to(crate)} <-> {mods[b].relative_to(crate)}")
        print(f"{name}: {len(pairs)} pair(s) of files that import each other")
        found += len(pairs)
    return found


if __name__ == "__main__":
    sys.exit(main())
