"""The README is a contract: its commands and the paper's numbers match the code; the CLI reference its --help."""
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_cli_reference_page_matches_every_commands_help():
    out = subprocess.run([sys.executable, "scripts/cli_reference.py", "--check"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_cli_reference_check_fails_when_the_page_drifts(tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import cli_reference
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    page = tmp_path / "cli.md"
    page.write_text((ROOT / "docs" / "cli.md").read_text().replace("--gainset FILE", "--gains FILE", 1))
    monkeypatch.setattr(cli_reference, "PAGE", page)
    monkeypatch.setenv("COLUMNS", "100")
    assert cli_reference.main(["--check"]) == 1


def test_ci_runs_exactly_the_readme_test_command():
    lines = [l for l in (ROOT / ".ci/run").read_text().splitlines() if l.strip() and not l.startswith("#")]
    assert lines[-1].strip() == "bash scripts/test-all.sh"
    blocks = re.findall(r"```sh\n(.*?)\n```", README, re.S)
    assert blocks[:2] == ["bash scripts/demo.sh", "bash scripts/test-all.sh"]


def test_the_papers_two_cases_in_the_readme_are_what_design_computes(paper_unconstrained, paper_disk):
    for res in (paper_unconstrained, paper_disk):
        K = ", ".join(f"{k:.5f}" for k in res.design.K).replace("-", "\u2212").replace("0.00000", "0")
        assert f"[{K}]" in README, K
        m = res.report()["metrics"]
        assert f"{m['rise_time_s']:.2f} s" in README and f"{m['J']:.3f}" in README
