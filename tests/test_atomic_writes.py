"""Outputs appear whole or not at all: Ctrl-C while a figure or a report is written leaves
the previous file (or none), never a truncated one."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from playmap.io.atomic import replacing, write_text
from playmap.plot import save_figure


def test_a_block_that_fails_leaves_the_old_file_and_no_partial(tmp_path: Path) -> None:
    out = tmp_path / "report.json"
    out.write_text("old\n")
    with pytest.raises(KeyboardInterrupt), replacing(out) as partial:
        partial.write_text("half of the new")
        raise KeyboardInterrupt
    assert out.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_a_block_that_ends_replaces_the_file(tmp_path: Path) -> None:
    out = tmp_path / "summary.md"
    out.write_text("old\n")
    write_text(out, "new\n")
    assert out.read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.md"]


@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg"])
def test_a_figure_interrupted_while_saved_leaves_the_old_figure(
    tmp_path: Path, suffix: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / f"map{suffix}"
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    save_figure(fig, out)
    whole = out.read_bytes()
    assert len(whole) > 200  # a real figure, written through the partial sibling

    def interrupted(path: Path, **kwargs: object) -> None:
        Path(path).write_bytes(whole[:100])  # the first bytes, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(fig, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_figure(fig, out)
    plt.close(fig)
    assert out.read_bytes() == whole
    assert [p.name for p in tmp_path.iterdir()] == [out.name]
