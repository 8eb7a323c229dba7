#!/usr/bin/env python3
"""Converts the Plaza1 range-only data set (Djugash & Singh, CMU; as redistributed in
borglab/gtsam examples/Data/Plaza1_*) into lprcal's formats (docs/formats.md):

  drive.csv      transponder,range_m,time_s   (asynchronous: no cycle column; the
                                               file's order is kept, unsorted in two places)
  odometry.csv   time_s,distance_m,heading_change_rad
  align.csv      transponder,x_m,y_m          (the surveyed tag positions, ground truth)
  site.toml      no known coordinates: a free frame

Usage: scripts/plaza1-convert.py SOURCE_DIR OUT_DIR
"""
import os
import sys


def rows(path):
    with open(path) as f:
        return [[float(v) for v in line.split()] for line in f if line.strip()]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    source, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    td = rows(os.path.join(source, "Plaza1_TD.txt"))
    dr = rows(os.path.join(source, "Plaza1_DR.txt"))
    tl = rows(os.path.join(source, "Plaza1_TL.txt"))
    with open(os.path.join(out, "drive.csv"), "w") as f:
        f.write("# Plaza1 (Djugash & Singh, CMU), Plaza1_TD.txt: antenna 2 to tags 0, 1, 5, 6\n")
        f.write("transponder,range_m,time_s\n")
        for time_s, _antenna, tag, range_m in td:
            f.write(f"{int(tag)},{range_m:.6f},{time_s:.4f}\n")
    with open(os.path.join(out, "odometry.csv"), "w") as f:
        f.write("# Plaza1 (Djugash & Singh, CMU), Plaza1_DR.txt: wheel odometry\n")
        f.write("time_s,distance_m,heading_change_rad\n")
        for time_s, distance, heading in dr:
            f.write(f"{time_s:.4f},{distance:.6f},{heading:.6f}\n")
    with open(os.path.join(out, "align.csv"), "w") as f:
        f.write("# Plaza1 (Djugash & Singh, CMU), Plaza1_TL.txt: surveyed tag positions\n")
        f.write("transponder,x_m,y_m\n")
        for tag, x, y in sorted(tl):
            f.write(f"{int(tag)},{x:.6f},{y:.6f}\n")
    with open(os.path.join(out, "site.toml"), "w") as f:
        f.write("# Plaza1: no known coordinates (a free frame); 2-D, so no heights.\n")
        f.write("# Range noise: the residuals after removing the scale have a median |r| of\n")
        f.write("# about 0.36 m (README of the data set), hence sigma 0.5 m.\n")
        f.write("[site]\nname = \"Plaza1 (Djugash & Singh, CMU)\"\n")
        f.write("antenna_height_m = 0.0\ntransponder_height_m = 0.0\n")
        f.write("tolerance_m = 0.6\nrange_sigma_m = 0.5\n")


if __name__ == "__main__":
    main()
