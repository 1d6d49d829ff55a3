#!/usr/bin/env python3
"""Checks a phasebench dataset with readers that are not ours.

- Hugging Face `datasets` loads it from the card's `configs`, decodes `image` as a PIL image
  (the Parquet schema's `huggingface` metadata) and sees `extrinsics` as a 16-float list.
- Foxglove's `mcap` + `mcap-protobuf-support` decode every episode log's protobuf messages
  with the schemas embedded in the file.
- If the `rerun` CLI is installed (`pip install rerun-sdk`), rerun's own MCAP loader converts
  each log and finds images, pinholes and transforms in it.

Not part of the test suite (it needs PyPI packages):
    pip install datasets pillow mcap mcap-protobuf-support [rerun-sdk]
    python3 scripts/outside_readers.py tests/fixtures/counting-tiny
"""

import glob
import json
import shutil
import subprocess
import sys
import tempfile

from datasets import load_dataset
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def channel_topics(reader) -> list:
    return sorted({c.topic for c in reader.get_summary().channels.values()})


def main(root: str) -> None:
    info = json.load(open(f"{root}/meta/info.json"))
    width, height = info["image"]["width"], info["image"]["height"]
    ds = load_dataset(root)
    for split, episodes in info["splits"].items():
        expected = len(episodes["episodes"]) * len(info["views"]) * info["num_phases"]
        assert ds[split].num_rows == expected, (split, ds[split].num_rows, expected)
        row = ds[split][0]
        assert row["image"].size == (width, height) and row["image"].mode == "RGB", row["image"]
        assert len(row["extrinsics"]) == 16 and len(row["intrinsics"]) == 9
        print(f"datasets: {split}: {ds[split].num_rows} rows, image {row['image'].size} {row['image'].mode}")

    for path in sorted(glob.glob(f"{root}/episodes/*/*.mcap")):
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            counts = {}
            for schema, channel, message in reader.iter_messages():
                counts[schema.name] = counts.get(schema.name, 0) + 1
                if channel.message_encoding == "json":
                    json.loads(message.data)
            f.seek(0)
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            protobuf_topics = [t for t in channel_topics(reader) if t not in ("/ground_truth", "/scene")]
            for schema, _channel, _message, decoded in reader.iter_decoded_messages(topics=protobuf_topics):
                if schema.name == "foxglove.CompressedImage":
                    assert decoded.format == "png" and decoded.data[:4] == b"\x89PNG"
        print(f"mcap: {path}: {dict(sorted(counts.items()))}")
        if shutil.which("rerun"):
            with tempfile.TemporaryDirectory() as tmp:
                rrd = f"{tmp}/episode.rrd"
                subprocess.run(["rerun", "mcap", "convert", path, "-o", rrd], check=True, capture_output=True)
                printed = subprocess.run(["rerun", "rrd", "print", rrd], check=True, capture_output=True, text=True).stdout
            for archetype in ("EncodedImage:blob", "Pinhole:image_from_camera", "Transform3D:quaternion"):
                assert archetype in printed, (path, archetype)
            print(f"rerun: {path}: EncodedImage, Pinhole and Transform3D found")
    print("outside readers: ok")


if __name__ == "__main__":
    main(sys.argv[1])
