"""Every code example of the README and of the reference guide runs (issue 22 item 3).

- Python: every fenced ```python block of README.md and every ``.. code-block:: python`` of
  docs/reference/*.rst is executed in a fresh namespace, in a temporary working directory (an
  example that writes files writes them there). A block that only illustrates (not meant to run)
  must say so: in Markdown the line ``<!-- illustrative -->`` right before the fence, in reST the
  option ``:class: illustrative``. No block is marked today.
- bash: every ``rps3 ...`` command shown parses with the real ``rps3`` parser (options in
  ``[...]`` are optional parts of the synopsis and parsed too; ``a|b`` alternatives: the first);
  parsing runs nothing.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest

from rps3_mj.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "reference"
ILLUSTRATIVE_MD = "<!-- illustrative -->"


@dataclass(frozen=True)
class Block:
    source: str  # file:line
    lang: str
    code: str
    illustrative: bool


def markdown_blocks(path: Path) -> list[Block]:
    lines = path.read_text(encoding="utf-8").splitlines()
    out, k = [], 0
    while k < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[k])
        if not m:
            k += 1
            continue
        start, lang = k, m.group(1)
        k += 1
        body = []
        while not lines[k].startswith("```"):
            body.append(lines[k])
            k += 1
        marked = start > 0 and lines[start - 1].strip() == ILLUSTRATIVE_MD
        rel = path.relative_to(ROOT)
        out.append(Block(f"{rel}:{start + 1}", lang, "\n".join(body) + "\n", marked))
        k += 1
    return out


def rst_blocks(path: Path, root: Path = ROOT) -> list[Block]:
    lines = path.read_text(encoding="utf-8").splitlines()
    out = []
    for k, line in enumerate(lines):
        m = re.match(r"^(\s*)\.\. code-block:: (\w+)\s*$", line)
        if not m:
            continue
        indent, lang = len(m.group(1)), m.group(2)
        j, opts = k + 1, []
        while j < len(lines) and re.match(r"^\s+:\w+:", lines[j]):
            opts.append(lines[j].strip())
            j += 1
        body = []
        while j < len(lines) and (
            not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent
        ):
            body.append(lines[j])
            j += 1
        code = "\n".join(body).strip("\n")
        pad = min(len(b) - len(b.lstrip()) for b in body if b.strip())
        code = "\n".join(b[pad:] for b in code.splitlines()) + "\n"
        marked = ":class: illustrative" in opts
        out.append(Block(f"{path.relative_to(root)}:{k + 1}", lang, code, marked))
    return out


def all_blocks() -> list[Block]:
    blocks = markdown_blocks(ROOT / "README.md")
    for p in sorted(GUIDE.glob("*.rst")):
        blocks += rst_blocks(p)
    return blocks


PYTHON = [b for b in all_blocks() if b.lang == "python" and not b.illustrative]
BASH = [b for b in all_blocks() if b.lang == "bash"]


def test_the_extractors_find_the_examples() -> None:
    """The README has its 2 Python examples and 6 bash blocks; the guide adds its own (a
    parser that finds nothing would make the tests below pass vacuously)."""
    readme = markdown_blocks(ROOT / "README.md")
    assert sum(b.lang == "python" for b in readme) >= 2
    assert sum(b.lang == "bash" for b in readme) >= 6
    assert any(b.source.startswith("docs/reference") for b in PYTHON)


def test_rst_extractor_on_a_sample(tmp_path: Path) -> None:
    page = tmp_path / "page.rst"
    page.write_text(
        "x\n\n.. code-block:: python\n   :class: illustrative\n\n   a = 1\n\n   b = 2\n\nafter\n"
        "\n.. code-block:: bash\n\n   rps3 simulate\n"
    )
    got = rst_blocks(page, root=tmp_path)
    assert [(b.lang, b.code, b.illustrative) for b in got] == [
        ("python", "a = 1\n\nb = 2\n", True),
        ("bash", "rps3 simulate\n", False),
    ]


@pytest.mark.parametrize("block", PYTHON, ids=[b.source for b in PYTHON])
def test_python_example_runs(block: Block, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    exec(compile(block.code, block.source, "exec"), {"__name__": "__example__"})


def _rps3_commands(code: str) -> list[str]:
    cmds = []
    for line in code.splitlines():
        line = line.split("#", 1)[0].strip()
        for part in re.split(r"&&|;", line):
            part = part.strip()
            if part.startswith("rps3 "):
                part = re.split(r"\s[>|]\s", part)[0]  # drop a redirection / pipe
                cmds.append(part)
    return cmds


#: the synopses' placeholders (metavariables) and a value each
PLACEHOLDERS = {"S": "1.5", "N": "2", "GB": "1", "DIR": "out_dir"}


def _synopsis_to_argv(cmd: str) -> list[str]:
    cmd = re.sub(r"\[([^\]]*)\]", r"\1", cmd)  # optional parts: parse them too
    argv = []
    for tok in shlex.split(cmd)[1:]:
        tok = tok.split("|")[0] if "|" in tok and not tok.startswith("tcp:") else tok
        argv.append(PLACEHOLDERS.get(tok, tok))
    return argv


def test_every_shown_rps3_command_parses() -> None:
    cmds = [c for b in BASH for c in _rps3_commands(b.code)]
    assert len(cmds) >= 7  # simulate, render x2, view, sweep x2, ...
    parser = build_parser()
    for cmd in cmds:
        argv = _synopsis_to_argv(cmd)
        try:
            parser.parse_args(argv)
        except SystemExit as e:
            pytest.fail(f"{cmd!r} does not parse (exit {e.code})")


def test_a_wrong_command_is_caught() -> None:
    """The check above can fail: an option rps3 does not have."""
    with pytest.raises(SystemExit):
        build_parser().parse_args(_synopsis_to_argv("rps3 simulate --no-such-option"))


def test_an_api_page_per_public_module() -> None:
    """docs/reference/api/ has one page per module of rps3_mj.public.MODULES, each documenting
    exactly that module (a new public module without a page, or a stale page, fails)."""
    from rps3_mj import public

    pages = {p.stem: p.read_text(encoding="utf-8") for p in (GUIDE / "api").glob("*.rst")}
    assert set(pages) == set(public.MODULES)
    for name, text in pages.items():
        assert f".. automodule:: {name}\n" in text
