"""The README and the docs pages: the two commands as CI and the setup script run them, and no broken link.

The mkdocs build itself (``mkdocs build --strict``, which also renders the API pages) runs in ``.ci/run``.
"""

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = sorted((ROOT / "docs").rglob("*.md"))

MAIN_COMMAND = (
    "bash scripts/setup.sh && .venv/bin/cacto train CactoPointMass-v0 --algo cacto-bic --seed 0 --minutes 8 "
    "--out out/main --resume"
)
TEST_COMMAND = "bash scripts/setup.sh && .venv/bin/python -m pytest -q"
# What .ci/run adds between the setup and the tests: the lint and the docs build.
CI_ONLY_STEPS = (".venv/bin/ruff ", ".venv/bin/mkdocs ")


def bash_blocks(text: str) -> list[str]:
    """The lines of every ```bash block of a Markdown text, stripped (indented blocks of list items included)."""
    blocks = re.findall(r"^[ \t]*```bash\n(.*?)^[ \t]*```", text, flags=re.M | re.S)
    return [line.strip() for block in blocks for line in block.splitlines() if line.strip()]


def ci_command() -> str:
    """The command line of .ci/run that sets up and tests (line continuations joined)."""
    text = (ROOT / ".ci" / "run").read_text().replace("\\\n", " ")
    lines = [line.strip() for line in text.splitlines() if line.strip().startswith("bash scripts/setup.sh")]
    assert len(lines) == 1, lines
    return " ".join(lines[0].split())


def steps(command: str) -> list[str]:
    return [" ".join(step.split()) for step in command.split("&&")]


def test_readme_holds_the_two_commands_exactly():
    commands = bash_blocks(README)
    assert MAIN_COMMAND in commands
    assert TEST_COMMAND in commands
    # the docs site's front page shows the same two
    assert {MAIN_COMMAND, TEST_COMMAND} <= set(bash_blocks((ROOT / "docs" / "index.md").read_text()))


def test_the_readme_test_command_is_what_ci_runs():
    ci = steps(ci_command())
    without_ci_steps = [s for s in ci if not s.startswith(CI_ONLY_STEPS)]
    assert without_ci_steps == steps(TEST_COMMAND), ci
    assert ci[0] == "bash scripts/setup.sh" and ci[-1] == ".venv/bin/python -m pytest -q"
    mkdocs = [s for s in ci if s.startswith(".venv/bin/mkdocs ")]
    assert len(mkdocs) == 1 and "--strict" in shlex.split(mkdocs[0]), mkdocs


def test_the_setup_script_gives_what_the_commands_call():
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert ".venv" in setup and "requirements.lock" in setup and "-e ." in setup
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'cacto = "cacto_algo.cli:main"' in pyproject  # .venv/bin/cacto
    lock = (ROOT / "requirements.lock").read_text()
    for package in ("pytest", "pytest-xdist", "ruff", "mkdocs", "mkdocstrings", "mkdocstrings-python"):
        assert re.search(rf"^{re.escape(package)}==", lock, flags=re.M), package


def nav_pages(text: str) -> list[str]:
    """The page paths named in mkdocs.yml's nav (``- Title: path.md`` entries)."""
    nav = text.split("\nnav:\n", 1)[1]
    nav = re.split(r"\n\S", nav, maxsplit=1)[0]  # up to the next top-level key
    return re.findall(r":\s*(\S+\.md)\s*$", nav, flags=re.M)


def test_every_page_named_in_mkdocs_yml_exists():
    config = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^docs_dir:\s*docs\s*$", config, flags=re.M)
    pages = nav_pages(config)
    for required in ("index.md", "envs.md", "algorithm.md", "trajopt.md", "torchrl.md", "aliengo.md", "benchmarks.md"):
        assert required in pages, required
    assert any(page.startswith("api/") for page in pages)
    for page in pages:
        assert (ROOT / "docs" / page).is_file(), page
    # every page of docs/ is in the nav (mkdocs would build an orphan page, but no reader would find it)
    assert {p.relative_to(ROOT / "docs").as_posix() for p in DOCS} <= set(pages)


LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def relative_links(text: str) -> list[str]:
    """The targets of the inline Markdown links and images of a text that are relative paths (code excluded)."""
    text = re.sub(r"^[ \t]*```.*?^[ \t]*```", "", text, flags=re.M | re.S)  # fenced code
    text = re.sub(r"`[^`\n]*`", "", text)  # inline code
    targets = LINK.findall(text)
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


def headings(path: Path) -> set[str]:
    """The anchors of a Markdown page's headings, as mkdocs' toc writes them."""
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.M | re.S)
    anchors = set()
    for title in re.findall(r"^#{1,6}\s+(.*?)\s*$", text, flags=re.M):
        title = re.sub(r"[`*]", "", title)
        slug = re.sub(r"[^\w\s-]", "", title).strip().lower()
        anchors.add(re.sub(r"[-\s]+", "-", slug))
    return anchors


@pytest.mark.parametrize("page", [ROOT / "README.md", *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_point_at_existing_files(page):
    for target in relative_links(page.read_text()):
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve()
        assert resolved.exists(), f"{page.name}: {target} -> {resolved} does not exist"
        if anchor and resolved.suffix == ".md":
            assert anchor in headings(resolved), f"{page.name}: no heading #{anchor} in {path}"


def test_the_link_checker_sees_links():
    assert relative_links("see [a](docs/a.md#x), ![b](b.png) and [c](https://x.org), `[d](d.md)`") == [
        "docs/a.md#x",
        "b.png",
    ]
    assert "defaults-and-the-measurements-behind-them" in headings(ROOT / "docs" / "algorithm.md")


def test_every_library_module_has_an_api_page():
    documented = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        documented |= set(re.findall(r"^::: ([\w.]+)\s*$", page.read_text(), flags=re.M))
    modules = set()
    for package in ("cacto_envs", "cacto_algo"):
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if not any(part.startswith("_") for part in parts) and path.stat().st_size:
                modules.add(".".join(parts))
    missing = sorted(modules - documented)
    assert not missing, f"no `::: module` block in docs/api/*.md for {missing}: add them to the page of their package"
    stale = sorted(documented - modules)
    assert not stale, f"docs/api/*.md documents modules that do not exist: {stale}"
