"""An independent reader of hipponav recordings (docs/recording.md): opens FILE with
the `mcap` package, decodes every message with the JSON Schema stored in the file
(the schema of its channel, nothing from hipponav), and compares the message counts
with `hipponav record info --json` (INFO.json).

    python3 tests/python/mcap_reader.py FILE.mcap INFO.json [--truncated]

--truncated: the file was left by a killed recorder (no footer): read it
record by record up to where it ends.
Prints "N passed, 0 failed" (the form run_peer_check expects).
"""
import json
import sys

try:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message, Schema, Metadata
    from mcap.exceptions import McapError
except ImportError:
    print("SKIP: python package mcap is not installed")
    sys.exit(0)


def validate(value, schema, path="$"):
    """The JSON Schema subset the recordings use: type, properties, required,
    additionalProperties, items, minItems, maxItems, minimum, maximum."""
    t = schema.get("type")
    if t == "object":
        if not isinstance(value, dict):
            raise ValueError(f"{path}: expected an object, got {value!r}")
        props = schema.get("properties", {})
        for k in schema.get("required", []):
            if k not in value:
                raise ValueError(f"{path}: field {k} missing")
        if schema.get("additionalProperties") is False:
            for k in value:
                if k not in props:
                    raise ValueError(f"{path}: field {k} not in the schema")
        for k, v in value.items():
            if k in props:
                validate(v, props[k], f"{path}.{k}")
    elif t == "array":
        if not isinstance(value, list):
            raise ValueError(f"{path}: expected an array")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise ValueError(f"{path}: {len(value)} items > maxItems {schema['maxItems']}")
        if "minItems" in schema and len(value) < schema["minItems"]:
            raise ValueError(f"{path}: {len(value)} items < minItems {schema['minItems']}")
        for i, v in enumerate(value):
            validate(v, schema.get("items", {}), f"{path}[{i}]")
    elif t == "integer":
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{path}: expected an integer, got {value!r}")
        if value < schema.get("minimum", value) or value > schema.get("maximum", value):
            raise ValueError(f"{path}: {value} outside [{schema.get('minimum')}, {schema.get('maximum')}]")
    elif t == "number":
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"{path}: expected a number, got {value!r}")
    elif t == "string":
        if not isinstance(value, str):
            raise ValueError(f"{path}: expected a string")
    elif t is not None:
        raise ValueError(f"{path}: schema type {t!r} unknown to this reader")


def records_of(path, truncated):
    """(schemas, channels, messages, metadata) from the file."""
    schemas, channels, messages, metadata = {}, {}, [], {}
    with open(path, "rb") as f:
        if not truncated:
            r = make_reader(f)
            for name_md in r.iter_metadata():
                metadata[name_md.name] = dict(name_md.metadata)
            for schema, channel, message in r.iter_messages():
                schemas[schema.id] = schema
                channels[channel.id] = channel
                messages.append(message)
            return schemas, channels, messages, metadata
        # No footer: a stream reader, up to the cut (the last finished chunk).
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
        except (McapError, EOFError, ValueError) as e:
            print(f"read up to the cut: {type(e).__name__}: {e}")
    return schemas, channels, messages, metadata


def main():
    path, info_path = sys.argv[1], sys.argv[2]
    truncated = "--truncated" in sys.argv[3:]
    info = json.load(open(info_path))
    schemas, channels, messages, metadata = records_of(path, truncated)
    passed = failed = 0

    def check(ok, what):
        nonlocal passed, failed
        if ok:
            passed += 1
        else:
            failed += 1
            print(f"FAIL: {what}")

    parsed = {}
    for sid, s in schemas.items():
        check(s.encoding == "jsonschema", f"schema {s.name}: encoding {s.encoding}")
        parsed[sid] = json.loads(s.data)
    counts = {}
    bad = 0
    for m in messages:
        ch = channels[m.channel_id]
        check_enc = ch.message_encoding == "json"
        try:
            value = json.loads(m.data)
            validate(value, parsed[ch.schema_id])
        except (ValueError, KeyError) as e:
            bad += 1
            if bad <= 5:
                print(f"FAIL: {ch.topic} sequence {m.sequence}: {e}")
            continue
        if not check_enc:
            bad += 1
            continue
        counts[ch.topic] = counts.get(ch.topic, 0) + 1
    check(bad == 0, f"{bad} messages did not decode with their schema")
    want = {t: v["messages"] for t, v in info["topics"].items() if v["messages"] > 0}
    check(counts == want, f"counts differ: python {counts} vs record info {want}")
    check(sum(counts.values()) == info["messages"],
          f"total {sum(counts.values())} vs record info {info['messages']}")
    check("hipponav" in metadata, f"metadata records {sorted(metadata)} lack hipponav")
    check(sum(counts.values()) > 0, "no messages at all")
    print(f"decoded {sum(counts.values())} messages on {len(counts)} topics with the stored schemas")
    print(f"{passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
