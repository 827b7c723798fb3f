-- Costs that do not grow with history (issue 17): each stride keeps the session-frame
-- position it leads to, and each session what the live state needs, so that a track page
-- is one indexed range and a restart reads one row per session, not every stride.

-- The running sums after this stride, over seqs 1..=seq, in seq order, before the anchor
-- (north, east, up and horizontal distance, m). NULL while a seq below is missing: the
-- writer fills them when the gap closes (and the server, once, for strides stored before
-- this migration: SQL's SUM does not add in the order the track does).
ALTER TABLE strides ADD COLUMN sum_north_m REAL;
ALTER TABLE strides ADD COLUMN sum_east_m REAL;
ALTER TABLE strides ADD COLUMN sum_up_m REAL;
ALTER TABLE strides ADD COLUMN sum_distance_m REAL;

-- The session's latest stride arrival and latest step (ms, server clock), and the motion
-- class of its highest seq that has one (with that seq).
ALTER TABLE sessions ADD COLUMN last_stride_ms INTEGER;
ALTER TABLE sessions ADD COLUMN last_step_ms INTEGER;
ALTER TABLE sessions ADD COLUMN gait TEXT
    CHECK (gait IS NULL OR gait IN ('walk', 'run', 'crawl', 'shuffle', 'stairs'));
ALTER TABLE sessions ADD COLUMN gait_seq INTEGER;

UPDATE sessions SET
    last_stride_ms = (SELECT max(received_ms) FROM strides WHERE session_id = sessions.id),
    last_step_ms = (SELECT max(step_ms) FROM strides WHERE session_id = sessions.id),
    gait_seq = (SELECT max(seq) FROM strides WHERE session_id = sessions.id AND gait IS NOT NULL);
UPDATE sessions SET
    gait = (SELECT gait FROM strides WHERE session_id = sessions.id AND seq = sessions.gait_seq)
    WHERE gait_seq IS NOT NULL;

-- A responder's alarms are replayed from its last clear and last restored contact.
CREATE INDEX events_by_responder_kind ON events (responder, kind, id);
