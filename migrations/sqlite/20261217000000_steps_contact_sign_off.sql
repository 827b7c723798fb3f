-- PASS that cannot be fooled and lost contact as an alarm (issue 15).

-- When a stride was a real step, on the server's clock (ms): the agent's time of the
-- stride moved onto the server's clock by the session's offset, never after it arrived.
-- NULL: not a step (a flushed or timed-out swing, a stride not integrated whole, one across
-- a gap, a few millimetres). Only steps move a responder for PASS.
ALTER TABLE strides ADD COLUMN step_ms INTEGER;
-- strides stored before: a step when flags has none of gap (1), swing-timeout (2),
-- untracked (4), time-anomaly (16) and it moved 5 cm or more, at its receive time
UPDATE strides SET step_ms = received_ms
    WHERE (flags & 23) = 0 AND dn_m * dn_m + de_m * de_m + du_m * du_m >= 0.0025;

-- The agent's clock on the server's: the least of (received - agent time) over the
-- session's strides, and of (created - agent start) (ms; NULL until known).
ALTER TABLE sessions ADD COLUMN clock_offset_ms INTEGER;
-- The agent closed the session: when (server clock) and why. NULL: open, or ended without
-- a word (killed, battery, out of range).
ALTER TABLE sessions ADD COLUMN closed_ms INTEGER;
ALTER TABLE sessions ADD COLUMN close_reason TEXT
    CHECK (close_reason IS NULL OR close_reason IN ('done', 'stopped'));

-- Events gain the contact kinds: the table is rebuilt, as SQLite cannot change a CHECK.
CREATE TABLE events_new (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    responder   TEXT NOT NULL REFERENCES responders (name),
    session_id  INTEGER NOT NULL REFERENCES sessions (id),
    kind        TEXT NOT NULL CHECK (kind IN ('pre-alert', 'alarm', 'ack', 'clear',
                    'lost-contact', 'contact-ack', 'contact-restored', 'signed-off')),
    at_ms       INTEGER NOT NULL
);
INSERT INTO events_new (id, responder, session_id, kind, at_ms)
    SELECT id, responder, session_id, kind, at_ms FROM events ORDER BY id;
DROP INDEX events_by_responder;
DROP TABLE events;
ALTER TABLE events_new RENAME TO events;
CREATE INDEX events_by_responder ON events (responder, id);
