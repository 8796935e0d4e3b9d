"""Reads a fleet's trajectory.parquet with pyarrow and checks that it holds exactly the rows of a
trajectory.csv of the same run (quadsim sim --trajectory-format csv): the same columns in the same
order, and every value the same double (the CSV holds each double's shortest round-trip text).

    python3 tests/compare_parquet_trajectory.py trajectory.parquet trajectory.csv

Exit status 0 and one line on stdout ("equal: R rows, C columns"), else 1 and the first
difference.
"""

import csv
import sys

import pyarrow.parquet as pq


def main(parquet_path: str, csv_path: str) -> int:
    table = pq.read_table(parquet_path)
    with open(csv_path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    if table.column_names != header:
        print(f"columns differ: parquet {table.column_names} csv {header}")
        return 1
    if table.num_rows != len(rows):
        print(f"rows differ: parquet {table.num_rows} csv {len(rows)}")
        return 1
    if str(table.schema.field("vehicle").type) != "uint32":
        print(f"vehicle column is {table.schema.field('vehicle').type}, not uint32")
        return 1
    for c, name in enumerate(header):
        column = table.column(name).to_pylist()
        parse = int if name == "vehicle" else float
        for r, row in enumerate(rows):
            want = parse(row[c])
            if column[r] != want:
                print(f"row {r} column {name}: parquet {column[r]!r} csv {want!r}")
                return 1
    print(f"equal: {table.num_rows} rows, {len(header)} columns")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
