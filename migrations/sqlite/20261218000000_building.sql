-- The building under the tracks (issue 15): storey height and where it lies on the earth,
-- a floor plan per storey, and named entrances that sessions start at.

-- One row (id 1) once a commander set it; until then the server's --storey-height-m holds
-- and exports are in local metres.
CREATE TABLE building (
    id              INTEGER PRIMARY KEY CHECK (id = 1),
    storey_height_m REAL NOT NULL CHECK (storey_height_m BETWEEN 1 AND 20),
    -- the building's origin on the earth (WGS84 degrees) and the bearing of its north
    -- axis from true north (degrees clockwise); all NULL: not placed on the earth
    lat             REAL CHECK (lat IS NULL OR lat BETWEEN -89.9 AND 89.9),
    lon             REAL CHECK (lon IS NULL OR lon BETWEEN -180 AND 180),
    rotation_deg    REAL,
    updated_ms      INTEGER NOT NULL,
    CHECK ((lat IS NULL) = (lon IS NULL))
);

-- Pixel (x right, y down) lies at east = origin_east + s (x cos r - y sin r),
-- north = origin_north - s (x sin r + y cos r), s = scale_m_per_px, r = rotation_deg.
CREATE TABLE floor_plans (
    floor           INTEGER PRIMARY KEY,
    name            TEXT NOT NULL,
    media_type      TEXT NOT NULL CHECK (media_type IN ('image/png', 'image/jpeg', 'image/svg+xml')),
    width_px        INTEGER NOT NULL CHECK (width_px > 0),
    height_px       INTEGER NOT NULL CHECK (height_px > 0),
    image           BLOB NOT NULL,
    scale_m_per_px  REAL NOT NULL CHECK (scale_m_per_px > 0),
    rotation_deg    REAL NOT NULL,
    origin_east_m   REAL NOT NULL,
    origin_north_m  REAL NOT NULL,
    updated_ms      INTEGER NOT NULL
);

CREATE TABLE entrances (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT NOT NULL UNIQUE,
    floor       INTEGER NOT NULL,
    north_m     REAL NOT NULL,
    east_m      REAL NOT NULL,
    up_m        REAL NOT NULL,
    -- which way one faces going in (degrees clockwise from the building's north)
    heading_deg REAL NOT NULL,
    created_ms  INTEGER NOT NULL
);

-- The entrance a session was started at, if any (by name: a removed entrance leaves it).
ALTER TABLE sessions ADD COLUMN entrance TEXT;
