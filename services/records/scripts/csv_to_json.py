#!/usr/bin/env python3
"""Independent check of the records CSV export (services/records/src/tests/export.rs).

Reads a CSV file with Python's own csv module (RFC 4180 quoting, CRLF line ends) and prints
{"header": [...], "rows": [{column: value}]} as JSON, every numeric column parsed by Python's
float(), so the Rust test can compare the values to the stored f64 bit for bit (json.dumps
writes floats in their shortest round-trip form).

Usage: csv_to_json.py FILE.csv
"""

import csv
import json
import sys

NUMERIC = {
    "resonance_hz", "loading_fraction", "duration_s", "sample_rate_hz", "start_time_s",
    "energy_at_resonance", "valid_seconds",
}
INTEGER = {"ordinal", "n_samples", "task_score", "excluded", "haptics"}


def main(path):
    # newline="" lets the csv module see the CRLFs and the line breaks inside quoted fields.
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f, strict=True)
        header = next(reader)
        rows = []
        for record in reader:
            if len(record) != len(header):
                raise SystemExit(f"row {reader.line_num}: {len(record)} fields, header has {len(header)}")
            row = {}
            for name, value in zip(header, record):
                if name in NUMERIC:
                    row[name] = float(value)
                elif name in INTEGER:
                    row[name] = int(value)
                elif name.endswith("_json") and value:
                    # JSON columns must hold JSON after the CSV round trip.
                    row[name] = json.loads(value)
                else:
                    row[name] = value
            rows.append(row)
    json.dump({"header": header, "rows": rows}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
