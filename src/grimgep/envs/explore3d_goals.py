"""The 20 Explore3D test goals: agent poses ``(x, z, dir)`` (metres, radians).

Chosen by scoring a 7x7 grid of positions per room x 16 directions: for each non-TV object,
the poses where it covers the most pixels (minus 0.3 x the pixels of everything else), the TV
never visible; two rounds over the 13 objects, stopping at 20. The comment of each pose lists
the objects visible from it (at 48x48, at least 4 pixels; the same sets at 1 pixel, the
Explore3D-v1 threshold, none of them showing any pixel of the TV).
"""

TEST_POSES: list[tuple[float, float, float]] = [
    (3.0, 0.6, 1.5708),  # clock
    (1.4, 2.2, 4.7124),  # box, couch
    (3.0, 0.6, 5.8905),  # barrel, duckie, wooden_chair
    (8.2, 0.6, 0.7854),  # impression
    (11.4, 3.0, 0.0),  # starry_night
    (6.6, 3.0, 5.1051),  # wooden_chair
    (9.8, 3.8, 1.5708),  # bench, impression
    (8.2, 5.4, 5.8905),  # duckie
    (3.0, 9.0, 4.3197),  # office_chair, office_desk
    (3.8, 10.6, 2.3562),  # couch, office_chair
    (5.4, 8.2, 4.3197),  # box, office_desk
    (4.6, 9.0, 0.0),  # airduct_grate
    (5.4, 8.2, 1.5708),  # potted_plant
    (3.0, 2.2, 1.9635),  # clock
    (3.0, 2.2, 3.927),  # couch
    (4.6, 2.2, 0.7854),  # barrel
    (8.2, 2.2, 1.1781),  # impression
    (11.4, 1.4, 5.4978),  # starry_night
    (9.0, 5.4, 2.7489),  # clock, wooden_chair
    (8.2, 3.0, 0.7854),  # bench, impression
]
