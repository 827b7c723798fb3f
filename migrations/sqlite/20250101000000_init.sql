-- Strider's schema: the only place it is defined (embedded by the server with sqlx::migrate!).
-- Times ending in _ms are server wall clock (ms since the Unix epoch) unless named agent_;
-- times ending in _s are the recording's own clock (s). Lengths are metres.

CREATE TABLE responders (
    name        TEXT PRIMARY KEY NOT NULL,
    created_ms  INTEGER NOT NULL
);

-- Bearer tokens, stored as the SHA-256 of the token; agent tokens belong to one responder.
CREATE TABLE tokens (
    hash        BLOB PRIMARY KEY NOT NULL,
    role        TEXT NOT NULL CHECK (role IN ('agent', 'commander')),
    responder   TEXT REFERENCES responders (name),
    created_ms  INTEGER NOT NULL,
    CHECK ((role = 'agent') = (responder IS NOT NULL))
);

-- One agent run of one responder, with its anchor in the building frame.
CREATE TABLE sessions (
    id                  INTEGER PRIMARY KEY AUTOINCREMENT,
    responder           TEXT NOT NULL REFERENCES responders (name),
    client_session      TEXT,
    agent_started_ms    INTEGER NOT NULL,
    north               TEXT NOT NULL CHECK (north IN ('true', 'initial-heading')),
    created_ms          INTEGER NOT NULL,
    last_contact_ms     INTEGER NOT NULL,
    acked_through       INTEGER NOT NULL DEFAULT 0,
    max_seq             INTEGER NOT NULL DEFAULT 0,
    anchor_north_m      REAL NOT NULL DEFAULT 0,
    anchor_east_m       REAL NOT NULL DEFAULT 0,
    anchor_up_m         REAL NOT NULL DEFAULT 0,
    anchor_rotation_deg REAL NOT NULL DEFAULT 0,
    anchor_floor        INTEGER NOT NULL DEFAULT 0,
    anchor_lat          REAL,
    anchor_lon          REAL,
    UNIQUE (responder, client_session)
);
CREATE INDEX sessions_by_responder ON sessions (responder, id);

-- Strides exactly as the agent sent them, plus the server's receive time.
CREATE TABLE strides (
    session_id      INTEGER NOT NULL REFERENCES sessions (id),
    seq             INTEGER NOT NULL CHECK (seq >= 1),
    agent_time_ms   INTEGER NOT NULL,
    t_start_s       REAL NOT NULL,
    t_depart_s      REAL NOT NULL,
    t_end_s         REAL NOT NULL,
    dn_m            REAL NOT NULL,
    de_m            REAL NOT NULL,
    du_m            REAL NOT NULL,
    heading_rad     REAL NOT NULL,
    heading_source  TEXT NOT NULL CHECK (heading_source IN ('magnetometer', 'gyroscope')),
    flags           INTEGER NOT NULL,
    received_ms     INTEGER NOT NULL,
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;

-- PASS alarm events: pre-alert, alarm, acknowledgement, clear.
CREATE TABLE events (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    responder   TEXT NOT NULL REFERENCES responders (name),
    session_id  INTEGER NOT NULL REFERENCES sessions (id),
    kind        TEXT NOT NULL CHECK (kind IN ('pre-alert', 'alarm', 'ack', 'clear')),
    at_ms       INTEGER NOT NULL
);
CREATE INDEX events_by_responder ON events (responder, id);
