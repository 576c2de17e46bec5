"""Python side of the Frazil v1 wire contract (proto/v1/*.fbs, proto/keys.md).

codec: encode/decode the v1 FlatBuffers messages (numpy views, no copies on decode).
keys:  build and parse the frazil/v1/... Zenoh key expressions.
v1:    the flatc-generated classes (proto/tools/generate.sh); prefer codec.
"""
from . import codec, keys  # noqa: F401

SCHEMA_VERSION = codec.SCHEMA_VERSION
