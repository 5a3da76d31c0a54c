"""The package's front matter agrees with itself: README, the demo, the quick preset, version, changelog, citation."""

import re
import tomllib
from pathlib import Path

from corerl.config import PRESET_DOCS, preset

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_the_readme_is_short_with_a_two_command_quick_start():
    assert len(README.splitlines()) <= 150
    block = re.search(r"## Quick start\n\n```bash\n(.*?)```", README, re.S).group(1)
    assert [line.split()[:2] for line in block.strip().splitlines()] == [["make", "demo"], ["make", "test"]]
    assert "## Install" in README and "Python 3.11" in README and "pip install -e ." in README
    assert PROJECT["requires-python"] == ">=3.11"
    install = " ".join(README.split("## Install")[1].split("##")[0].split())
    for extra in PROJECT["optional-dependencies"]:  # every extra is named, with what it brings
        assert re.search(rf"`{extra}` \([^)]+\)", install), extra


def test_the_first_paragraph_says_what_the_two_rewards_are_before_naming_f_p_and_f_c():
    first = README.split("\n\n")[1]
    assert first.index("**formal reward** is a short Python program") < first.index("(F_c)")
    assert first.index("(F_c)") < first.index("(F_p)") < first.index("**residual reward** is learned")


def test_the_demo_the_readme_and_the_quick_preset_agree():
    demo = re.search(r"^demo:.*\n\t\$\(VENV\)/bin/(corerl train .*)$", (ROOT / "Makefile").read_text(), re.M).group(1)
    assert f"`{demo.replace(' --eval-every', chr(10) + '--eval-every')}`" in README  # the command, as make runs it
    steps = int(re.search(r"--steps (\d+)", demo).group(1))
    quick = preset("quick")
    said = [
        f"{quick.frm.candidates} candidates × {quick.frm.candidate_steps:,} steps",
        f"a refinement every {quick.frm.update_every:,}",
        f"a formal-only warm-up to step {quick.random_steps + quick.core.warmup_steps:,}",
        f"{quick.rrm.queries_per_session} preference queries every {quick.rrm.query_every:,}",
        f"{steps // 1000}k of",
        f"{quick.steps // 1000}k",
    ]
    readme = " ".join(README.split())
    for phrase in said:
        assert phrase in PRESET_DOCS["quick"], phrase
        assert phrase in readme, phrase


def test_one_version_in_pyproject_the_changelog_and_the_citation():
    version = PROJECT["version"]
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert re.findall(r"^## \[(\d+\.\d+\.\d+)\]", changelog, re.M) == [version, "0.1.0"]  # newest first
    assert re.search(r"^version: (.+)$", (ROOT / "CITATION.cff").read_text(), re.M).group(1) == version
    assert "version =" not in (ROOT / "src" / "corerl" / "__init__.py").read_text()  # read from the metadata


def test_the_license_and_the_citation():
    assert PROJECT["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License\n")
    cff = (ROOT / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in cff and "preferred-citation:" in cff and "type: conference-paper" in cff
    assert (
        'title: "CoRe: Combined Rewards with Vision-Language Model Feedback for Preference-Aligned Reinforcement' in cff
    )
    assert [m for m in re.findall(r"family-names: (\w+)", cff)] == ["Ni", "Lu", "Cai"]  # the paper's \icmlauthor list
    assert "ICML 2026" in cff and "year: 2026" in cff


def test_the_sac_depth_of_each_preset_is_the_one_the_docs_give():
    """docs/fidelity.md and the depth study: MetaWorld (the default preset) at the authors' 3 hidden layers, the
    demo's quick budget and the paper's table (SACConfig, rope-water) at 2, cloth at the paper's 3."""
    depths = {name: preset(name).sac.hidden_layers for name in ("metaworld", "quick", "rope-water", "cloth")}
    assert depths == {"metaworld": 3, "quick": 2, "rope-water": 2, "cloth": 3}
    from corerl.config import SACConfig

    assert SACConfig().hidden_layers == 2
    fidelity = (ROOT / "docs" / "fidelity.md").read_text()
    assert "| hidden layers | 2; cloth 3 | `hidden_depth` 3" in fidelity and "MW: 3 (the `metaworld` preset" in fidelity
