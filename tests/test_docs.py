"""The docs run: every ```python and ```bash block of README.md and docs/*.md is executed as a
user pastes it, and every relative link and anchor resolves (issue 23).

Markers: one HTML comment on the line right before a block's opening fence (invisible on the page):

    <!-- run -->                   run the block as it stands
    <!-- run: horizon=0.05 -->      ... with every stop time in it (`stop_time=20.0`, `"stop_time": 4.0`,
                                   `--stop-time 2`, `--stopTime 20.0001`) replaced by 0.05 s
    <!-- run: continue -->          a Python block that goes on in the same interpreter as the run
                                   block before it on the page (it uses the names that one defined)
    <!-- run: slow -->              the test is marked slow (over ~10 s)
    <!-- run: exit=1 -->            a bash block whose last command is expected to exit 1
    <!-- run: skip reason=TEXT -->  not run; the test reports "not applicable: TEXT"
    <!-- output -->                 before a block without a language: what the last run block
                                   printed; its lines must appear, in order and contiguous, in that
                                   block's output, where a line `...` stands for any lines and
                                   `<text>` inside a line for any text

Options combine (`<!-- run: continue horizon=0.05 slow -->`). A ```python or ```bash block
without a marker fails test_every_runnable_block_is_marked; a block that only shows text (usage,
output, a listing) has no language, or `text`/`toml`, and is never run.

How a block runs: in a fresh temporary folder holding links to the repository's files (.venv,
tests/, examples/, the packages, ...), so relative paths work as from the repository root, and
`build/`: the session's FMUs (conftest `fmu_dir`) with their references attached, as `spacerobot
build` leaves them, in `build/fmus`, and the session's SSPs (`ssp_dir`) as `build/ssp`. Nothing
is built again: Python blocks run with `orchestrator.runs.build` (the build cache every function
calls before it runs) replaced by "build/ is up to date", so no block needs the native FMUs.
Python blocks run with the venv's Python (a run of `continue` blocks in one process, each block
compiled under the name `page:line`, so a traceback names the block); bash blocks with
`bash -e -o pipefail`, the venv's bin first on PATH (an activated venv).
"""
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md"] + sorted((REPO / "docs").glob("*.md"))
RUNNABLE = ("python", "bash")
FENCE = re.compile(r"^```([\w-]*)\s*$")
MARKER = re.compile(r"^<!--\s*run(?::\s*(.*?))?\s*-->\s*$")
OUTPUT_MARKER = re.compile(r"^<!--\s*output\s*-->\s*$")
# what the fresh folder links to (the repository root as a user has it, without build/ and out/)
LINKED = (".venv", "benchmarks", "controllers", "docs", "examples", "fmus", "orchestrator", "plant",
          "scripts", "tests", "pyproject.toml", "README.md")
SEP = "=== docs block"


@dataclass
class Block:
    page: str           # relative to the repository
    line: int           # of the opening fence (1-based)
    lang: str
    code: str
    options: Optional[dict] = None      # the run marker's options; None: no marker
    output: Optional[str] = None        # the <!-- output --> block after it
    group: List["Block"] = field(default_factory=list)

    @property
    def name(self):
        return f"{self.page}:{self.line}"


def parse_options(text: str, where: str) -> dict:
    """The options of a run marker: {"horizon": float, "continue": bool, "slow": bool,
    "exit": int, "skip": reason or None}."""
    opts = {"horizon": None, "continue": False, "slow": False, "exit": 0, "skip": None}
    text = (text or "").strip()
    if text.startswith("skip"):
        reason = text[len("skip"):].strip()
        if not reason.startswith("reason=") or not reason[len("reason="):].strip():
            raise ValueError(f"{where}: `skip` needs `reason=...`")
        opts["skip"] = reason[len("reason="):].strip()
        return opts
    for token in text.split():
        key, _, value = token.partition("=")
        if key in ("continue", "slow") and not value:
            opts[key] = True
        elif key == "horizon" and value:
            opts["horizon"] = float(value)
        elif key == "exit" and value:
            opts["exit"] = int(value)
        else:
            raise ValueError(f"{where}: unknown run option {token!r} (known: horizon=, continue, slow, exit=, "
                             "skip reason=)")
    return opts


def parse_page(path: Path) -> List[Block]:
    lines = path.read_text().splitlines()
    page = path.relative_to(REPO).as_posix()
    blocks, i, last_run = [], 0, None
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and lines[j].rstrip() != "```":
            j += 1
        code = "\n".join(lines[start + 1:j]) + "\n"
        before = lines[start - 1] if start > 0 else ""
        block = Block(page, start + 1, lang, code)
        marker = MARKER.match(before)
        if marker:
            block.options = parse_options(marker.group(1), block.name)
        if OUTPUT_MARKER.match(before):
            if last_run is None or lang:
                raise ValueError(f"{block.name}: an output block has no language and follows a run block")
            last_run.output = code
        elif block.options is not None and block.options["skip"] is None:
            last_run = block
        blocks.append(block)
        i = j + 1
    return blocks


def all_blocks() -> List[Block]:
    return [b for p in PAGES for b in parse_page(p)]


def groups() -> List[Block]:
    """The run blocks, each `continue` block appended to the group of the run block before it."""
    out = []
    for b in all_blocks():
        if b.lang not in RUNNABLE or b.options is None or b.options["skip"] is not None:
            continue
        if b.options["continue"]:
            if not out or out[-1].page != b.page or b.lang != "python" or out[-1].lang != "python":
                raise ValueError(f"{b.name}: `continue` needs a Python run block before it on the page")
            out[-1].group.append(b)
        else:
            b.group = [b]
            out.append(b)
    return out


def with_horizon(code: str, horizon: Optional[float]) -> str:
    if horizon is None:
        return code
    h = repr(horizon)
    code = re.sub(r"\bstop_time=[0-9.eE+-]+", f"stop_time={h}", code)
    code = re.sub(r"([\"']stop_time[\"']\s*:\s*)[0-9.eE+-]+", rf"\g<1>{h}", code)
    return re.sub(r"(--stop-time|--stopTime)(\s+)[0-9.eE+-]+", rf"\g<1>\g<2>{h}", code)


def output_pattern(shown: str) -> "re.Pattern":
    parts = []
    for line in shown.rstrip("\n").splitlines():
        if line.strip() == "...":
            parts.append(r"(?:[^\n]*\n)*?")
            continue
        pieces = re.split(r"<[^<>\n]*>", line.rstrip())
        parts.append(r"[ \t]*" + ".*?".join(re.escape(p.strip() if k == 0 else p) for k, p in enumerate(pieces))
                     + r"[ \t]*\n")
    return re.compile("".join(parts))


# --------------------------------------------------------------------------- the structure
def test_every_runnable_block_is_marked():
    unmarked = [b.name for b in all_blocks() if b.lang in RUNNABLE and b.options is None]
    assert not unmarked, f"```python/```bash blocks without a <!-- run ... --> marker: {unmarked}"
    marked_text = [b.name for b in all_blocks() if b.lang not in RUNNABLE and b.options is not None]
    assert not marked_text, f"a run marker on a block that is neither python nor bash: {marked_text}"


def test_markers_parse_and_outputs_follow_run_blocks():
    assert groups()        # raises ValueError naming the block for a bad marker
    with pytest.raises(ValueError, match="unknown run option 'horizn=1'"):
        parse_options("horizn=1", "x.md:1")
    assert with_horizon('simulate("p", stop_time=20.0); {"stop_time": 4.0}; --stop-time 2', 0.05) == \
        'simulate("p", stop_time=0.05); {"stop_time": 0.05}; --stop-time 0.05'
    assert output_pattern("a <x> b\n...\nend\n").search("pre\na 1.5 b\nmore\nstuff\nend\n")
    assert not output_pattern("a <x> b\nend\n").search("a 1 b\nmiddle\nend\n")


def _slug(heading: str) -> str:
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _outside_code(path: Path) -> List[str]:
    out, inside = [], False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            inside = not inside
            continue
        if not inside:
            out.append(line)
    return out


def _anchors(path: Path) -> set:
    return {_slug(line.lstrip("#")) for line in _outside_code(path) if re.match(r"^#{1,6} ", line)}


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def test_every_relative_link_and_anchor_resolves():
    broken = []
    for page in PAGES:
        for line in _outside_code(page):
            for target in LINK.findall(re.sub(r"`[^`]*`", "", line)):
                if re.match(r"^[a-z]+:", target):
                    continue            # http(s), mailto: not checked here
                path, _, anchor = target.partition("#")
                dest = (page.parent / path).resolve() if path else page
                if not dest.exists():
                    broken.append(f"{page.relative_to(REPO)}: {target} (no such file)")
                elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                    broken.append(f"{page.relative_to(REPO)}: {target} (no heading #{anchor})")
    assert not broken, "\n".join(broken)


# --------------------------------------------------------------------------- running them
@pytest.fixture(scope="module")
def docs_build(fmu_dir, ssp_dir, tmp_path_factory):
    """build/: copies of the session's FMUs with their references attached (as `spacerobot build`
    does, orchestrator/validation/attach.py), the session's SSPs."""
    import shutil
    from orchestrator import validation
    out = tmp_path_factory.mktemp("docs_build") / "build"
    (out / "fmus").mkdir(parents=True)
    for m in validation.MODELS:
        shutil.copy2(fmu_dir / f"{m}.fmu", out / "fmus")
    validation.attach_references(out / "fmus", quiet=True)
    (out / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return out


def fresh_folder(tmp_path: Path, build: Path) -> Path:
    tmp_path.mkdir()
    for name in LINKED:
        if (REPO / name).exists():
            (tmp_path / name).symlink_to(REPO / name)
    (tmp_path / "build").symlink_to(build, target_is_directory=True)
    return tmp_path


_RUNNER = textwrap.dedent(f"""
    import json, sys
    from pathlib import Path
    if __name__ == "__main__":          # worker processes (Dask) import this file again
        from orchestrator import runs
        runs.build = lambda build_dir=runs.BUILD, *args, **kwargs: (Path(build_dir) / "fmus", Path(build_dir) / "ssp")
        ns = {{"__name__": "__main__"}}
        for b in json.load(open(sys.argv[1])):
            print("\\n{SEP}", b["name"], flush=True)
            exec(compile(b["code"], b["name"], "exec"), ns)
            sys.stdout.flush()
""")


def run_group(first: Block, cwd: Path, tmp: Path):
    """(exit status, {block name: its output}) of a group, in cwd, with TMPDIR=tmp."""
    env = dict(os.environ, MPLBACKEND="Agg", TMPDIR=str(tmp),
               PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    if first.lang == "python":
        script = cwd / ".docs_blocks.json"
        script.write_text(json.dumps([{"name": b.name, "code": with_horizon(b.code, b.options["horizon"])}
                                      for b in first.group]))
        runner = cwd / ".docs_runner.py"
        runner.write_text(_RUNNER)
        res = subprocess.run([sys.executable, str(runner), str(script)], cwd=cwd, env=env, capture_output=True,
                             text=True, timeout=900)
        chunks = res.stdout.split(f"\n{SEP} ")[1:]
        outputs = {c.split("\n", 1)[0]: (c.split("\n", 1) + [""])[1] for c in chunks}
    else:
        res = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", with_horizon(first.code, first.options["horizon"])],
                             cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
        outputs = {first.name: res.stdout}
    return res, outputs


def _params():
    params = []
    for b in all_blocks():
        if b.lang in RUNNABLE and b.options is not None and b.options["skip"] is not None:
            params.append(pytest.param(b, id=b.name))
    for g in groups():
        marks = [pytest.mark.slow] if any(b.options["slow"] for b in g.group) else []
        params.append(pytest.param(g, id=g.name, marks=marks))
    return params


@pytest.mark.parametrize("block", _params())
def test_block_runs(block, request, tmp_path):
    if block.options["skip"] is not None:
        pytest.skip(f"not applicable: {block.name}: {block.options['skip']}")
    cwd = fresh_folder(tmp_path / "cwd", request.getfixturevalue("docs_build"))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    t0 = time.perf_counter()
    res, outputs = run_group(block, cwd, tmp)
    want = block.group[-1].options["exit"]
    assert res.returncode == want, (f"{block.name} exited {res.returncode}, not {want} ({time.perf_counter() - t0:.1f} s):\n"
                                    f"{res.stdout[-3000:]}\n{res.stderr[-4000:]}")
    for b in block.group:
        if b.output is not None:
            got = outputs.get(b.name, "")
            assert output_pattern(b.output).search(got), (f"{b.name}: the output the page shows:\n{b.output}\n"
                                                          f"is not in what it printed:\n{got[-3000:]}")
    # dask's shared scratch folder (two lock files, kept by design for every Dask process of
    # the machine; a sweep's LocalCluster, orchestrator/sweeps/engine.py) is not ours to remove
    left = sorted(p.name for p in tmp.iterdir() if p.name != "dask-scratch-space")
    assert not left, f"{block.name} left temporary files in TMPDIR: {left}"
