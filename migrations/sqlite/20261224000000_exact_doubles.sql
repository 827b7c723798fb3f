-- Every double of a stride kept bit for bit (issue 18). A column of REAL affinity stores a
-- double with no fractional part as an integer, so -0.0 came back as +0.0 (the agent's
-- `du_m` is often -0.0). A column with no declared type stores a bound double as it is;
-- the CHECKs keep these doubles. The table is rebuilt: SQLite cannot change a column's
-- type in place.
CREATE TABLE strides_exact (
    session_id      INTEGER NOT NULL REFERENCES sessions (id),
    seq             INTEGER NOT NULL CHECK (seq >= 1),
    agent_time_ms   INTEGER NOT NULL,
    t_start_s       NOT NULL CHECK (typeof(t_start_s) = 'real'),
    t_depart_s      NOT NULL CHECK (typeof(t_depart_s) = 'real'),
    t_end_s         NOT NULL CHECK (typeof(t_end_s) = 'real'),
    dn_m            NOT NULL CHECK (typeof(dn_m) = 'real'),
    de_m            NOT NULL CHECK (typeof(de_m) = 'real'),
    du_m            NOT NULL CHECK (typeof(du_m) = 'real'),
    heading_rad     NOT NULL CHECK (typeof(heading_rad) = 'real'),
    heading_source  TEXT NOT NULL CHECK (heading_source IN ('magnetometer', 'gyroscope')),
    flags           INTEGER NOT NULL,
    received_ms     INTEGER NOT NULL,
    gait            TEXT
        CHECK (gait IS NULL OR gait IN ('walk', 'run', 'crawl', 'shuffle', 'stairs')),
    step_ms         INTEGER,
    sum_north_m     CHECK (sum_north_m IS NULL OR typeof(sum_north_m) = 'real'),
    sum_east_m      CHECK (sum_east_m IS NULL OR typeof(sum_east_m) = 'real'),
    sum_up_m        CHECK (sum_up_m IS NULL OR typeof(sum_up_m) = 'real'),
    sum_distance_m  CHECK (sum_distance_m IS NULL OR typeof(sum_distance_m) = 'real'),
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;

-- read from REAL columns, every value is a double again (its sign, if it was -0.0, is lost)
INSERT INTO strides_exact (session_id, seq, agent_time_ms, t_start_s, t_depart_s, t_end_s,
    dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms, gait, step_ms,
    sum_north_m, sum_east_m, sum_up_m, sum_distance_m)
SELECT session_id, seq, agent_time_ms, t_start_s, t_depart_s, t_end_s,
    dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms, gait, step_ms,
    sum_north_m, sum_east_m, sum_up_m, sum_distance_m
FROM strides;

DROP TABLE strides;
ALTER TABLE strides_exact RENAME TO strides;
