-- Each stride's motion class as the agent's tracker saw it (issue 14): NULL for strides of
-- an agent older than the class.
ALTER TABLE strides ADD COLUMN gait TEXT
    CHECK (gait IS NULL OR gait IN ('walk', 'run', 'crawl', 'shuffle', 'stairs'));
