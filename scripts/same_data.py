#!/usr/bin/env python3
"""Whether two phasebench datasets hold the same data where their bytes differ only because
their writers speak different format versions (scripts/same_behaviour.sh asks this when shards
or logs are not byte-identical): every Parquet shard's rows and schema, and every MCAP log's
messages (topic, schema, times, payload bytes) and metadata, and `meta/stats.json`, equal once the format version
(`phasebench.format_version` in the shards, `format_version` in the logs, the MCAP header's `library`) is set aside. Prints one line per dataset
and exits 1 on the first real difference, naming the file and what differs.

    pip install pyarrow mcap
    python3 scripts/same_data.py OLD_DIR NEW_DIR
"""
import glob, os, sys

import pyarrow.parquet as pq
from mcap.reader import make_reader

VERSION_KEYS = {b"phasebench.format_version", "format_version"}


def parquet_view(path):
    t = pq.read_table(path)
    meta = {k: v for k, v in (t.schema.metadata or {}).items() if k not in VERSION_KEYS}
    versions = {v.decode() for k, v in (t.schema.metadata or {}).items() if k in VERSION_KEYS}
    return t.replace_schema_metadata(None), meta, versions


def mcap_view(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        library = r.get_header().library
        messages = [(c.topic, s.name if s else None, s.data if s else None, m.log_time, m.publish_time, m.data)
                    for s, c, m in r.iter_messages(log_time_order=False)]
        records = list(r.iter_metadata())
    meta = [(m.name, {k: v for k, v in m.metadata.items() if k not in VERSION_KEYS}) for m in records]
    versions = {m.metadata.get("format_version") for m in records} - {None}
    return messages, meta, versions | {library.rsplit(" ", 1)[-1]}


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = sys.argv[1:]
    rel = lambda root, pattern: sorted(os.path.relpath(p, root) for p in glob.glob(f"{root}/{pattern}", recursive=True))
    versions = (set(), set())
    for pattern, view in (("data/**/*.parquet", parquet_view), ("episodes/**/*.mcap", mcap_view)):
        files = rel(a, pattern)
        if files != rel(b, pattern):
            sys.exit(f"{a} and {b} hold different {pattern} files")
        for f in files:
            (*da, va), (*db, vb) = view(os.path.join(a, f)), view(os.path.join(b, f))
            for x, y, what in zip(da, db, ("content", "metadata")):
                if (x.equals(y) if hasattr(x, "equals") else x == y) is False:
                    sys.exit(f"{f}: {what} differs")
            versions[0].update(va), versions[1].update(vb)
    with open(f"{a}/meta/stats.json", "rb") as x, open(f"{b}/meta/stats.json", "rb") as y:
        if x.read() != y.read():
            sys.exit("meta/stats.json differs")
    show = lambda v: "/".join(sorted(v))
    print(f"same data in {len(rel(a, 'data/**/*.parquet'))} shards, {len(rel(a, 'episodes/**/*.mcap'))} "
          f"logs and the stats; format version {show(versions[0])} -> {show(versions[1])}")


main()
