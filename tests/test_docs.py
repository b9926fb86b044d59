"""The documentation describes the code as it is: the generated scene-key
reference is current and every relative link resolves."""

from __future__ import annotations

import pathlib
import re

from hybrid.scene import scene_reference

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_scene_key_reference_is_current():
    """``docs/scene_keys.md`` is what ``scripts/scene_reference.py`` writes
    from the validation rules today (regenerate it after changing a key)."""
    assert (ROOT / "docs" / "scene_keys.md").read_text(encoding="utf-8") == scene_reference() + "\n"


def test_every_relative_link_and_picture_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)\)", page.read_text(encoding="utf-8")):
            if "://" not in target and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken


def test_readme_starts_with_the_two_commands_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    assert blocks[0].startswith("python -m pip install . && hybrid simulate knee_flexion")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    assert blocks[1] == ci


def test_shipped_scenes_keep_the_inversion_check_or_say_why():
    """A shipped scene runs with the inside-out check on; one that turns it off
    says on that line why (a cell that truly folds)."""
    import re

    from hybrid import data
    from hybrid.scene import list_scenes, load_scene
    off = []
    for name in list_scenes():
        if load_scene(name).simulation.allow_inverted:
            line = next(x for x in data.path(f"scenes/{name}.toml").read_text().splitlines()
                        if x.startswith("allow_inverted"))
            assert re.search(r"#\s*\S.{20,}", line), (name, line)
            off.append(name)
    assert off == ["knee_flexion_paper_model"], off
