#!/usr/bin/env python3
"""Checks the relative links of the project's Markdown files and the `BENCHMARKS.md#anchor`
references in the code.

Every `[text](target)` and `![alt](target)` outside code in README.md, BENCHMARKS.md, CHANGELOG.md
and docs/**/*.md must name a file or folder that exists (relative to the Markdown file), and a
`#anchor` into a Markdown file must be one of its headings (GitHub's rule: lower case, punctuation
dropped, spaces to hyphens, repeats numbered). `BENCHMARKS.md#anchor` in src/, python/, shaders/,
scripts/ and tests/ must be a heading of BENCHMARKS.md. Prints one line per broken link
(file:line: target: why) and exits 1 if there is any.

    python3 scripts/check_links.py
"""

import re
import sys
import unicodedata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^()\s]+(?:\([^()]*\))?[^()\s]*)(?:\s+\"[^\"]*\")?\)")
CODE_ANCHOR = re.compile(r"BENCHMARKS\.md#([A-Za-z0-9_\-]+)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"`([^`]*)`", r"\1", heading.strip())
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    out = []
    for ch in text.lower():
        cat = unicodedata.category(ch)
        if ch in " -_" or cat[0] in "LN":
            out.append("-" if ch == " " else ch)
    return "".join(out)


def strip_code(lines, inline=True):
    """The lines with fenced blocks blanked (and inline code removed), numbered from 1."""
    fenced = False
    for number, line in enumerate(lines, 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            yield number, ""
            continue
        if fenced:
            yield number, ""
        else:
            yield number, re.sub(r"`[^`]*`", "", line) if inline else line


def anchors(path: Path, cache={}):
    if path not in cache:
        seen, found = {}, set()
        for _, line in strip_code(path.read_text(encoding="utf-8").splitlines(), inline=False):
            match = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
            if not match:
                continue
            base = slug(match.group(1))
            count = seen.get(base, 0)
            seen[base] = count + 1
            found.add(base if count == 0 else f"{base}-{count}")
        cache[path] = found
    return cache[path]


def check_target(source: Path, number: int, target: str, errors: list):
    if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
        return
    path_part, _, anchor = target.partition("#")
    resolved = (source.parent / path_part).resolve() if path_part else source
    where = f"{source.relative_to(ROOT)}:{number}: {target}"
    if not resolved.exists():
        errors.append(f"{where}: no such file")
    elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
        errors.append(f"{where}: no heading with anchor #{anchor}")


def main() -> int:
    errors = []
    markdown = [ROOT / name for name in ("README.md", "BENCHMARKS.md", "CHANGELOG.md")]
    markdown = [p for p in markdown if p.exists()] + sorted((ROOT / "docs").rglob("*.md"))
    links = 0
    for path in markdown:
        for number, line in strip_code(path.read_text(encoding="utf-8").splitlines()):
            for match in LINK.finditer(line):
                links += 1
                check_target(path, number, match.group(1), errors)
    benchmarks = ROOT / "BENCHMARKS.md"
    code_refs = 0
    for folder in ("src", "python", "shaders", "scripts", "tests", "benches"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix not in (".rs", ".py", ".pyi", ".wgsl", ".sh") or not path.is_file() \
                    or path == Path(__file__).resolve():
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                for match in CODE_ANCHOR.finditer(line):
                    code_refs += 1
                    if match.group(1) not in anchors(benchmarks):
                        errors.append(f"{path.relative_to(ROOT)}:{number}: BENCHMARKS.md#"
                                      f"{match.group(1)}: no heading with that anchor")
    for error in errors:
        print(error)
    print(f"{len(markdown)} Markdown files, {links} links, {code_refs} BENCHMARKS.md anchors in "
          f"the code: {len(errors)} broken")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
