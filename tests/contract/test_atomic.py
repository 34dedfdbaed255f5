"""platoonctl.atomic: a written file appears whole or not at all, and no temp file stays."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from platoonctl import atomic


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_write_text_creates_the_whole_file_and_its_folder(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "a.txt"
    atomic.write_text(target, "line 1\nline 2\n")
    assert target.read_text() == "line 1\nline 2\n"
    assert _leftovers(target.parent) == []


def test_a_failing_writer_leaves_the_old_file_and_no_temp_file(tmp_path: Path) -> None:
    target = tmp_path / "result.csv"
    target.write_text("old, complete\n")
    with pytest.raises(RuntimeError, match="mid-write"), atomic.replacing(target) as tmp:
        tmp.write_text("new, half")
        raise RuntimeError("mid-write")
    assert target.read_text() == "old, complete\n"
    assert _leftovers(tmp_path) == []


def test_an_interrupt_leaves_nothing_behind(tmp_path: Path) -> None:
    target = tmp_path / "never.json"
    with pytest.raises(KeyboardInterrupt), atomic.replacing(target) as tmp:
        tmp.write_text("{")
        raise KeyboardInterrupt
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_an_oserror_names_the_target_not_the_temp_file(tmp_path: Path) -> None:
    target = tmp_path / "full.bin"
    with pytest.raises(OSError) as info, atomic.replacing(target):
        raise OSError(28, "No space left on device")
    assert info.value.filename == str(target)
    assert info.value.errno == 28
    assert _leftovers(tmp_path) == []


def test_two_writers_of_one_target_do_not_collide(tmp_path: Path) -> None:
    target = tmp_path / "shared.txt"
    contents = {name: name * 200_000 for name in ("a", "b")}
    temps: dict[str, Path] = {}
    both_open = threading.Barrier(2)

    def writer(name: str) -> None:
        with atomic.replacing(target) as tmp:
            temps[name] = tmp
            tmp.write_text(contents[name])
            both_open.wait(timeout=10)  # both temp files exist at the same time

    threads = [threading.Thread(target=writer, args=(n,)) for n in contents]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert temps["a"] != temps["b"]
    assert all(t.parent == tmp_path for t in temps.values())
    assert target.read_text() in contents.values()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("options", [
    {},
    {"sort_keys": True},
    {"indent": None, "ensure_ascii": False},
    {"default": str, "end": ""},
])
def test_write_json_bytes_equal_json_dumps(tmp_path: Path, options: dict) -> None:
    obj = {"z": 1.5, "a": [1, 2, {"ü": float("nan")}], "p": Path("/x")}
    options = dict(options)
    end = options.pop("end", "\n")
    dumps = {"indent": 2, **options}
    if "default" not in options:
        obj.pop("p")
    target = tmp_path / "doc.json"
    atomic.write_json(target, obj, end=end, **options)
    assert target.read_bytes() == (json.dumps(obj, **dumps) + end).encode()


def test_new_files_honour_the_umask_like_a_plain_write(tmp_path: Path) -> None:
    plain, atomic_file = tmp_path / "plain", tmp_path / "atomic"
    plain.write_text("x")
    atomic.write_text(atomic_file, "x")
    assert atomic_file.stat().st_mode == plain.stat().st_mode


def test_write_csv_and_parquet_read_back(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    df = pd.DataFrame({"a": [1, 2], "b": [0.5, float("nan")]})
    atomic.write_csv(tmp_path / "t.csv", df, index=False)
    assert (tmp_path / "t.csv").read_text() == df.to_csv(index=False)
    atomic.write_parquet(tmp_path / "t.parquet", df, index=False)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "t.parquet"), df)
    assert _leftovers(tmp_path) == []


def test_save_figure_keeps_the_format_of_the_target_name(tmp_path: Path) -> None:
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    atomic.save_figure(fig, tmp_path / "f.png", dpi=50)
    atomic.save_figure(fig, tmp_path / "f.pdf")
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "f.pdf").read_bytes()[:5] == b"%PDF-"
    assert _leftovers(tmp_path) == []


def test_torch_save_loads_back(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    target = tmp_path / "ck" / "checkpoint.pt"
    atomic.torch_save({"w": torch.arange(3)}, target)
    assert torch.equal(torch.load(target, weights_only=True)["w"], torch.arange(3))


def test_publish_dir_into_absent_empty_and_full_targets(tmp_path: Path) -> None:
    def work(text: str) -> Path:
        w = tmp_path / "out.partial"
        w.mkdir()
        (w / "summary.json").write_text(text)
        return w

    final = tmp_path / "out"
    atomic.publish_dir(work("1"), final, overwrite=False)  # absent
    assert (final / "summary.json").read_text() == "1"
    with pytest.raises(FileExistsError):
        atomic.publish_dir(work("2"), final, overwrite=False)
    assert (final / "summary.json").read_text() == "1"  # the old result is kept
    atomic.publish_dir(tmp_path / "out.partial", final, overwrite=True)
    assert (final / "summary.json").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no .old-* left
    empty = tmp_path / "empty"
    empty.mkdir()
    atomic.publish_dir(work("3"), empty, overwrite=False)  # an empty folder counts as free
    assert (empty / "summary.json").read_text() == "3"
