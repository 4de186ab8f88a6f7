#!/usr/bin/env python3
"""Validates JSON documents against a JSON schema (draft 2020-12) with the independent
`jsonschema` package; prints {"FILE": [error messages]} as JSON.

Usage: validate_schema.py SCHEMA FILE...
Needs: pip install jsonschema
"""
import json
import sys

from jsonschema import Draft202012Validator


def main() -> None:
    with open(sys.argv[1]) as f:
        schema = json.load(f)
    Draft202012Validator.check_schema(schema)
    validator = Draft202012Validator(schema)
    out = {}
    for path in sys.argv[2:]:
        with open(path) as f:
            doc = json.load(f)
        out[path] = [
            f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
            for e in validator.iter_errors(doc)
        ]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
