"""The documentation site's generated parts, without building the site (no mkdocs needed): the CLI
reference comes from the command line's own parsers, so a new config field is on the page without
editing it; the hooks that fill the page and rewrite links; every page is in the navigation."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from introspect import cli
from introspect.cli_reference import cli_reference, command_markdown, command_parser
from introspect.options import option

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _hook(name: str):
    spec = importlib.util.spec_from_file_location(f"docs_hook_{name}", DOCS / "hooks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_new_config_field_appears_in_the_reference_without_editing_a_page(monkeypatch):
    import introspect.env.config as env_config

    assert "--grip-force" not in command_markdown("expert")

    @dataclasses.dataclass
    class WithNewField(env_config.EvaluationConfig):
        """EvaluationConfig and one more field, declared the way every option is."""

        grip_force: float = option(0.5, "how hard the gripper closes (a field only this test declares)",
                                   low=0.0, high=1.0)

    monkeypatch.setattr(env_config, "EvaluationConfig", WithNewField)  # where cli.COMMANDS["expert"] finds it
    page = command_markdown("expert")
    row = next(line for line in page.splitlines() if line.startswith("| `--grip-force"))
    assert row == ("| `--grip-force GRIP_FORCE` | how hard the gripper closes (a field only this test declares) "
                   "(default 0.5) | number in [0, 1] |")
    assert "[--grip-force GRIP_FORCE]" in page  # the usage line too
    assert "--grip-force" in cli_reference()  # and so the whole page


def test_every_option_of_every_command_is_in_the_reference():
    page = cli_reference()
    for name in cli.COMMANDS:
        assert f"## introspect {name}\n" in page
        assert f"(#introspect-{name})" in page  # the list of commands links each section
        for action in command_parser(name)._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert any(f"`{flag}" in page for flag in action.option_strings or [action.dest]), (name, action.dest)


def test_the_reference_states_bounds_choices_and_requirements():
    vae = command_markdown("train-vae")
    assert "| `--data DATA` **(required)** |" in vae
    assert "| `--kl-reduction` |" in vae and "one of `sum`, `mean`, `batchmean`" in vae
    assert "| `--no-standardize` |" in vae and "| switch |" in vae
    assert "number in (0, 10]" in vae  # --lr: more than 0, at most 10
    behaviours = command_markdown("train-behaviours")
    assert "| `--episodes A G R` |" in behaviours and "3 × integer in [0, " in behaviours
    report = command_markdown("report")
    assert "| `dir` **(required)** |" in report and "an existing folder" in report


def test_the_hook_fills_the_committed_page_and_leaves_others_alone():
    hook = _hook("cli_reference")
    page = (DOCS / "reference" / "cli.md").read_text(encoding="utf-8")
    assert hook.MARKER in page
    assert not re.search(r"^\| `--", page, re.MULTILINE)  # no option is written by hand on the page
    filled = hook.on_page_markdown(page, SimpleNamespace(file=SimpleNamespace(src_uri=hook.PAGE)), {}, None)
    assert hook.MARKER not in filled and "## introspect train-choreographer" in filled
    other = SimpleNamespace(file=SimpleNamespace(src_uri="index.md"))
    assert hook.on_page_markdown("text " + hook.MARKER, other, {}, None) == "text " + hook.MARKER
    with pytest.raises(ValueError, match="marker"):
        hook.on_page_markdown("no marker", SimpleNamespace(file=SimpleNamespace(src_uri=hook.PAGE)), {}, None)


def test_a_link_to_a_repository_file_outside_docs_becomes_its_path(tmp_path):
    hook = _hook("repo_links")
    (tmp_path / "docs" / "sub").mkdir(parents=True)
    (tmp_path / "examples").mkdir()
    (tmp_path / "examples" / "x.py").write_text("")
    (tmp_path / "ARCHITECTURE.md").write_text("")
    (tmp_path / "docs" / "other.md").write_text("")
    md = ("[`examples/x.py`](../examples/x.py), [the map](../ARCHITECTURE.md#stages), "
          "[ARCHITECTURE.md](../ARCHITECTURE.md), [other](other.md), [gone](../gone.py), "
          "[web](https://example.org/a.md), ![figure](../examples/x.py)\n"
          "```\n[in code](../ARCHITECTURE.md)\n```\n")
    out = hook.rewrite(md, tmp_path / "docs", tmp_path / "docs", tmp_path)
    assert out == ("`examples/x.py`, the map (`ARCHITECTURE.md`), `ARCHITECTURE.md`, [other](other.md), "
                   "[gone](../gone.py), [web](https://example.org/a.md), ![figure](../examples/x.py)\n"
                   "```\n[in code](../ARCHITECTURE.md)\n```\n")
    nested = hook.rewrite("[x](../../examples/x.py)", tmp_path / "docs" / "sub", tmp_path / "docs", tmp_path)
    assert nested == "x (`examples/x.py`)"


def test_sphinx_roles_in_docstrings_read_as_code():
    hook = _hook("docstring_roles")
    html = ("see :func:<code>~.vae.vae_health</code>, :class:<code>Preset</code> and "
            ":data:<code>~introspect.cli.COMMANDS</code>; <code>plain</code>")
    assert hook.plain(html) == ("see <code>vae_health</code>, <code>Preset</code> and <code>COMMANDS</code>; "
                                "<code>plain</code>")


def test_every_page_is_in_the_navigation_and_every_entry_exists():
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    nav = config[config.index("\nnav:"):]
    entries = set(re.findall(r"^\s*- (?:[^\n]*?: )?([\w/.-]+\.md)\s*$", nav, re.MULTILINE))
    outside = set(re.findall(r"^\s+/([\w/.-]+\.md)\s*$", config[config.index("not_in_nav:"):], re.MULTILINE))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert entries <= pages, f"in the nav but missing: {sorted(entries - pages)}"
    assert pages - outside <= entries, f"pages not in the nav: {sorted(pages - outside - entries)}"


def test_the_rendering_check_finds_each_fault_class_and_passes_a_clean_page():
    hook = _hook("rendering")
    clean = ("<table><thead><tr><th>kind</th><th>core time</th></tr></thead><tbody><tr><td>vae</td>"
             "<td>44.0 min</td><td>p = 1.9e-05</td></tr></tbody></table><ol><li>a</li></ol>"
             "<p><code>--retract-steps</code></p>")
    assert hook.problems(clean) == []
    faults = ("<table><thead><tr><th></th><th> </th></tr></thead><tbody><tr><td>2.689e+04</td></tr></tbody>"
              "</table><ol start=\"5\"><li>x</li></ol><p>- -retract-steps</p>")
    found = hook.problems(faults)
    assert len(found) == 4 and any("header row is empty" in p for p in found) and any("starts at 5" in p for p in found)
    assert any("2.689e+04" in p for p in found) and any("- -r" in p for p in found)
    page = '<link href="/assets/x.css"><script src="/assets/y.js"></script><a href="//cdn.example/z">'
    assert hook.relative_root(page) == '<link href="assets/x.css"><script src="assets/y.js"></script>' \
                                       '<a href="//cdn.example/z">'
