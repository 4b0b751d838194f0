#!/usr/bin/env python3
"""Draws the office example map (examples/maps/office.yaml + office.pgm), a ROS map_server
occupancy grid of 20 m x 12 m at 5 cm: six rooms off a corridor, walls with door gaps, furniture
blocks, and unknown space around the building and in one unscanned corner.

Deterministic and stdlib only: `python3 scripts/draw_office_map.py` rewrites the two files
identically. Geometry is given in metres from the map's lower-left corner (the YAML's origin).
"""

import os

RES = 0.05
WIDTH_M, HEIGHT_M = 20.0, 12.0
W, H = round(WIDTH_M / RES), round(HEIGHT_M / RES)

# map_saver's shades: occupied black, free near-white, unknown grey.
OCCUPIED, FREE, UNKNOWN = 0, 254, 205

WALL = 0.2  # outer walls
PARTITION = 0.1  # inner walls

# The building's outline; outside it is unknown.
BUILDING = (0.5, 0.5, 19.5, 11.5)
# The corridor runs along x between these heights.
CORRIDOR_Y = (5.0, 7.0)
# Rooms below the corridor are split at these x; rooms above at these.
SOUTH_SPLITS = (6.5, 13.0)
NORTH_SPLITS = (8.0, 14.0)
DOOR = 1.0

# The x of each door gap's centre in the corridor walls: one per room.
SOUTH_DOORS = (2.5, 9.0, 15.5)
NORTH_DOORS = (5.0, 10.0, 17.5)
# Doors between neighbouring rooms: (x of the partition, y of the gap's centre).
SIDE_DOORS = ((6.5, 2.0), (14.0, 9.0))

FURNITURE = [
    # Room A (south-west): two desks and a shelf along the outer wall.
    (1.2, 1.2, 2.8, 2.0),
    (4.0, 1.2, 5.6, 2.0),
    (0.7, 3.4, 1.1, 4.6),
    # Room B (south-middle): a meeting table and a cabinet.
    (8.5, 2.0, 11.0, 3.2),
    (12.3, 0.8, 12.8, 1.8),
    # Room C (south-east): a row of desks.
    (14.0, 1.0, 15.6, 1.8),
    (16.4, 1.0, 18.0, 1.8),
    (17.8, 3.0, 19.0, 4.2),
    # Corridor: a printer in a niche.
    (11.5, 6.6, 12.3, 6.9),
    # Room D (north-west): a sofa and a low table.
    (1.0, 10.4, 3.4, 11.2),
    (1.6, 8.6, 2.8, 9.4),
    (6.2, 7.6, 7.6, 8.4),
    # Room E (north-middle): desks back to back.
    (9.0, 9.2, 10.6, 10.0),
    (9.0, 10.0, 10.6, 10.8),
    (12.0, 7.8, 13.4, 8.6),
    # Room F (north-east): a shelf and a table.
    (18.6, 7.6, 19.2, 9.6),
    (15.0, 9.6, 16.4, 10.6),
]

# A corner SLAM never saw (behind the shelf in room F).
UNSCANNED = (18.3, 10.0, 19.5, 11.5)


def draw():
    img = [[UNKNOWN] * W for _ in range(H)]

    def fill(x0, y0, x1, y1, value):
        # Every pixel whose centre lies in [x0, x1) x [y0, y1); row 0 is the top (largest y).
        for r in range(H):
            y = HEIGHT_M - (r + 0.5) * RES
            if not (y0 <= y < y1):
                continue
            row = img[r]
            for c in range(W):
                x = (c + 0.5) * RES
                if x0 <= x < x1:
                    row[c] = value

    bx0, by0, bx1, by1 = BUILDING
    fill(bx0, by0, bx1, by1, OCCUPIED)
    fill(bx0 + WALL, by0 + WALL, bx1 - WALL, by1 - WALL, FREE)

    # Corridor walls, with one door per room.
    for y in CORRIDOR_Y:
        fill(bx0, y - PARTITION / 2, bx1, y + PARTITION / 2, OCCUPIED)
    for x in SOUTH_DOORS:
        y = CORRIDOR_Y[0]
        fill(x - DOOR / 2, y - PARTITION, x + DOOR / 2, y + PARTITION, FREE)
    for x in NORTH_DOORS:
        y = CORRIDOR_Y[1]
        fill(x - DOOR / 2, y - PARTITION, x + DOOR / 2, y + PARTITION, FREE)

    # Partitions between rooms.
    for x in SOUTH_SPLITS:
        fill(x - PARTITION / 2, by0, x + PARTITION / 2, CORRIDOR_Y[0], OCCUPIED)
    for x in NORTH_SPLITS:
        fill(x - PARTITION / 2, CORRIDOR_Y[1], x + PARTITION / 2, by1, OCCUPIED)
    for x, y in SIDE_DOORS:
        fill(x - PARTITION, y - DOOR / 2, x + PARTITION, y + DOOR / 2, FREE)

    for box in FURNITURE:
        fill(*box, OCCUPIED)
    fill(*UNSCANNED, UNKNOWN)
    return img


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = os.path.join(root, "examples", "maps")
    os.makedirs(out, exist_ok=True)
    img = draw()
    header = f"P5\n# permap office example, drawn by scripts/draw_office_map.py\n{W} {H}\n255\n".encode()
    with open(os.path.join(out, "office.pgm"), "wb") as f:
        f.write(header + bytes(v for row in img for v in row))
    with open(os.path.join(out, "office.yaml"), "w") as f:
        f.write(
            "# The office example map (scripts/draw_office_map.py), in ROS map_server format.\n"
            "image: office.pgm\n"
            "mode: trinary\n"
            f"resolution: {RES}\n"
            "origin: [0.0, 0.0, 0.0]\n"
            "negate: 0\n"
            "occupied_thresh: 0.65\n"
            "free_thresh: 0.196\n"
        )


if __name__ == "__main__":
    main()
