"""The README is a front page linking every page in docs/; the pages stay inside the repo and in sync."""
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"\]\(([^)\s]+)\)")
# a path that leaves the repository: up past its root, or absolute into the filesystem
UP = re.compile(r"(?<![\w.])(?:\.\./)+[\w.-]+")
ABSOLUTE = re.compile(r"(?<![\w.:/<])/(?:work|home|root|mnt|srv|opt|shared|Users)/[\w.-]+")


def _scripts_module(name):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(ROOT / "scripts"))


def _local_links(path):
    """(target file, anchor) of every relative Markdown link in ``path``."""
    for target in LINK.findall(path.read_text()):
        if re.match(r"[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        yield (path.parent / file).resolve() if file else path.resolve(), anchor


def _anchors(path):
    """GitHub's anchors of the headings in ``path``."""
    heads = re.findall(r"^#+ (.+)$", re.sub(r"```.*?```", "", path.read_text(), flags=re.S), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def test_readme_front_page_is_at_most_200_lines():
    assert len(README.read_text().splitlines()) <= 200


def test_readme_links_every_page_in_docs():
    linked = {target for target, _ in _local_links(README)}
    assert PAGES and [p.name for p in PAGES if p.resolve() not in linked] == []


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_every_relative_link_points_to_a_file_and_heading_in_the_repo(path):
    for target, anchor in _local_links(path):
        assert target.is_relative_to(ROOT) and target.exists(), f"{path.name}: {target}"
        if anchor and target.suffix == ".md":
            assert anchor in _anchors(target), f"{path.name}: #{anchor} not a heading of {target.name}"


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_no_page_names_a_path_outside_the_repo(path):
    text = path.read_text()
    outside = [m for m in UP.findall(text) if not (path.parent / m).resolve().is_relative_to(ROOT)]
    assert outside + ABSOLUTE.findall(text) == [], path.name


def test_outside_path_patterns_catch_what_they_are_for():
    page = ROOT / "docs" / "x.md"
    assert UP.findall("see `../shared/paper/DIGEST.md`") == ["../shared"]
    assert not (page.parent / "../../shared").resolve().is_relative_to(ROOT)
    assert (page.parent / "../contract").resolve().is_relative_to(ROOT)
    assert ABSOLUTE.findall("in /work/shared/paper/") == ["/work/shared"]
    assert ABSOLUTE.findall("tcp/127.0.0.1:7447 and modal-pid/v1/node/N/ack") == []


def test_protocol_page_matches_its_generator():
    out = subprocess.run([sys.executable, "scripts/protocol_reference.py", "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_protocol_check_fails_when_the_page_drifts(tmp_path, monkeypatch):
    gen = _scripts_module("protocol_reference")
    page = tmp_path / "protocol.md"
    page.write_text((ROOT / "docs" / "protocol.md").read_text().replace("0x280", "0x290", 1))
    monkeypatch.setattr(gen, "PAGE", page)
    assert gen.main(["--check"]) == 1


def test_rst_simple_table_becomes_markdown_with_continuation_rows():
    gen = _scripts_module("protocol_reference")
    rst = "\n".join(["====  =======", "key   payload", "====  =======", "a     x|y", "      more",
                     "b     <doc>", "====  ======="])
    assert gen.rst_to_markdown(rst).splitlines() == [
        "| key | payload |", "|---|---|", "| a | x\\|y<br>more |", "| b | &lt;doc> |"]


def test_gain_set_key_table_refuses_a_key_without_a_meaning(monkeypatch):
    gen = _scripts_module("protocol_reference")
    monkeypatch.setattr(gen, "GAINSET_KEYS", {k: v for k, v in gen.GAINSET_KEYS.items() if k != "io"})
    with pytest.raises(SystemExit, match=r"new \['io'\]"):
        gen.gainset_section()
