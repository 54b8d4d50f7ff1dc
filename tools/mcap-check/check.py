"""Reads a polyarm recording with the reference MCAP reader (not the Rust
crate that wrote it) and checks it the way a viewer would: every channel has
a schema, every message decodes with its channel's schema, the file is
chunked and indexed. A protobuf channel's messages are decoded with the
FileDescriptorSet in its schema (`mcap-protobuf-support`, Google's
`protobuf`), and a message that does not parse, or holds a field the schema
does not name, fails; a JSON channel (recordings made before protobuf)
validates against its JSON Schema. Compressed chunks (zstd, lz4) are read by
`mcap` itself. Prints one JSON object: message counts per topic, encodings,
schema names, the first and last log time per topic (ns), chunk
compression and sizes, attachment names, the schema's field names per
topic, and the number of messages that failed.

    python check.py run.mcap
"""

import json
import sys

import jsonschema
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def unknown_fields(message):
    """Fields the schema does not name, in the message or any message inside it."""
    n = len(UnknownFieldSet(message))
    for field, value in message.ListFields():
        if field.message_type is None:
            continue
        for inner in value if field.is_repeated else [value]:
            n += unknown_fields(inner)
    return n


class Checker:
    def __init__(self):
        self.protobuf = DecoderFactory()
        self.decoders = {}
        self.fields = {}

    def check(self, schema, channel, message):
        """Raises when the message does not decode or validate."""
        topic = channel.topic
        if topic not in self.decoders:
            self.decoders[topic] = self.decoder(schema, channel)
        self.decoders[topic](message.data)

    def decoder(self, schema, channel):
        if channel.message_encoding == "protobuf":
            decode = self.protobuf.decoder_for(channel.message_encoding, schema)
            self.fields[channel.topic] = [
                f.name for f in decode(b"").DESCRIPTOR.fields
            ]

            def check(data):
                unknown = unknown_fields(decode(data))
                if unknown:
                    raise ValueError(f"{unknown} fields the schema does not name")

            return check
        if channel.message_encoding == "json":
            validator = jsonschema.Draft202012Validator(json.loads(schema.data))
            self.fields[channel.topic] = sorted(json.loads(schema.data)["properties"])
            return lambda data: validator.validate(json.loads(data))
        raise ValueError(f"message encoding {channel.message_encoding}")


def main(path):
    counts, invalid, first_error = {}, 0, None
    encodings, schemas, log_times = {}, {}, {}
    checker = Checker()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            encodings[topic] = [channel.message_encoding, schema.encoding if schema else None]
            schemas[topic] = schema.name if schema else None
            first, last = log_times.get(topic, [message.log_time, message.log_time])
            log_times[topic] = [min(first, message.log_time), max(last, message.log_time)]
            try:
                checker.check(schema, channel, message)
            except Exception as e:  # any failure to decode is one invalid message
                invalid += 1
                if first_error is None:
                    first_error = f"{topic}: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
        attachments = [a.name for a in reader.iter_attachments()]
    chunks = summary.chunk_indexes if summary else []
    print(
        json.dumps(
            {
                "counts": counts,
                "encodings": encodings,
                "schemas": schemas,
                "log_times": log_times,
                "chunks": len(chunks),
                # A chunk index with no message has start and end time 0,
                # which a viewer takes for the file's start (1970).
                "chunks_without_messages": sum(1 for c in chunks if not c.message_index_offsets),
                "first_chunk_start": min((c.message_start_time for c in chunks), default=None),
                "compression": sorted({c.compression for c in chunks}),
                "chunk_bytes": sum(c.compressed_size for c in chunks),
                "chunk_bytes_uncompressed": sum(c.uncompressed_size for c in chunks),
                "statistics_messages": summary.statistics.message_count if summary and summary.statistics else None,
                "attachments": attachments,
                "fields": checker.fields,
                "invalid": invalid,
                "first_error": first_error,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
