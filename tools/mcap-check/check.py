"""Reads a polyarm recording with the reference MCAP reader (not the Rust
crate that wrote it) and checks it the way a viewer would: every channel has
a JSON Schema, every message is JSON that validates against its channel's
schema, the file is chunked and indexed. Prints one JSON object:
message counts per topic, encodings, chunk and attachment counts, and the
number of messages that failed validation.

    python check.py run.mcap
"""

import json
import sys

import jsonschema
from mcap.reader import make_reader


def main(path):
    counts, invalid, first_error = {}, 0, None
    encodings = {}
    validators = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            encodings[topic] = [channel.message_encoding, schema.encoding if schema else None]
            if topic not in validators:
                validators[topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
            try:
                validators[topic].validate(json.loads(message.data))
            except (ValueError, jsonschema.ValidationError) as e:
                invalid += 1
                if first_error is None:
                    first_error = f"{topic}: {str(e).splitlines()[0]}"
        attachments = [a.name for a in reader.iter_attachments()]
    print(
        json.dumps(
            {
                "counts": counts,
                "encodings": encodings,
                "chunks": len(summary.chunk_indexes) if summary else 0,
                "statistics_messages": summary.statistics.message_count if summary and summary.statistics else None,
                "attachments": attachments,
                "invalid": invalid,
                "first_error": first_error,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
