import argparse
import json
from collections import Counter

import pytest
from conftest import balanced, write_native

from monitor.labels import CLASSES
from monitor.recordings import Recording, load_records
from monitor.splits import SPLITS, extend_split, load_split, make_split


def test_split_is_stratified_seeded_and_70_10_20():
    records = [
        Recording(id=f"{a}-{label}-{i}", action=a, label=label, source="native", path=None)
        for a, label, n in (
            ("push", "success", 40),
            ("push", "miss", 20),
            ("pour", "spill", 30),
            ("pour", "success", 10),
        )
        for i in range(n)
    ]
    split = make_split(records, seed=3)
    assert sorted(sum(split.values(), [])) == sorted(r.id for r in records)
    assert [len(split[s]) for s in SPLITS] == [70, 10, 20]
    stratum = {r.id: (r.action, r.label) for r in records}
    for key, n in Counter(stratum.values()).items():
        test = sum(stratum[i] == key for i in split["test"])
        assert abs(test - 0.2 * n) <= 1, key
    assert make_split(records, seed=3) == split and make_split(records, seed=4) != split


def test_an_extended_split_keeps_every_part_and_deals_only_the_new_recordings():
    def recs(action, label, start, n):
        return [
            Recording(id=f"{action}-{label}-{i}", action=action, label=label, source="native", path=None)
            for i in range(start, start + n)
        ]

    old_records = recs("push", "success", 0, 40) + recs("pour", "spill", 0, 30)
    new_records = recs("push", "success", 40, 20) + recs("pour", "spill", 30, 10) + recs("pour", "success", 0, 30)
    old = make_split(old_records, seed=1)
    grown = extend_split(old, old_records + new_records, seed=5)
    dealt = make_split(new_records, seed=5)
    for name in SPLITS:  # the old parts untouched, then the new recordings dealt as a split of their own
        assert grown[name] == old[name] + dealt[name]
    assert [len(grown[s]) - len(old[s]) for s in SPLITS] == [42, 6, 12]
    assert sorted(sum(grown.values(), [])) == sorted(r.id for r in old_records + new_records)
    assert extend_split(grown, old_records + new_records, seed=5) == grown  # nothing new: nothing moves


def test_split_command_writes_extends_and_refuses(tmp_path, capsys):
    from monitor import cli

    labels = balanced(CLASSES, 4)
    small = write_native(tmp_path / "small", labels)
    grown = write_native(tmp_path / "grown", labels + balanced(CLASSES, 2))  # the same 24 ids, then 12 more
    parser = argparse.ArgumentParser(prog="fino-twin")
    cli.add_commands(parser.add_subparsers(dest="command", required=True))

    def run(*argv):
        args = parser.parse_args(list(argv))
        return args.func(args)

    assert run("split", "--data", str(small), "--out", str(tmp_path / "a.json")) == 0
    first = load_split(tmp_path / "a.json")
    assert sorted(sum(first.values(), [])) == sorted(r.id for r in load_records(small).records)
    capsys.readouterr()
    assert (
        run(
            "split",
            "--data",
            str(grown),
            "--extend",
            str(tmp_path / "a.json"),
            "--out",
            str(tmp_path / "b.json"),
            "--json",
        )
        == 0
    )
    counts = json.loads(capsys.readouterr().out.splitlines()[-1])
    old_ids = {r.id for r in load_records(small).records}
    new_records = [r for r in load_records(grown).records if r.id not in old_ids]
    assert counts["added"] == {name: len(ids) for name, ids in make_split(new_records, seed=0).items()}
    assert sum(counts["added"].values()) == 12 and counts["test"] == len(first["test"]) + counts["added"]["test"]
    second = load_split(tmp_path / "b.json")
    assert all(set(first[name]) <= set(second[name]) for name in SPLITS)
    assert json.loads((tmp_path / "b.json").read_text())["extends"] == str(tmp_path / "a.json")
    with pytest.raises(ValueError, match="a.json exists"):
        run("split", "--data", str(small), "--out", str(tmp_path / "a.json"))
    with pytest.raises(ValueError, match="lacks"):  # the grown split names recordings the small folder lacks
        run("split", "--data", str(small), "--extend", str(tmp_path / "b.json"), "--out", str(tmp_path / "c.json"))
    assert not (tmp_path / "c.json").exists()
