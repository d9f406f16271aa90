-- switchpush's SQLite schema, version 3: nothing a re-leased task does is
-- counted twice (issue 11, finding 2). A task whose lease lapses runs again
-- as its next attempt (tasks.attempts); what each attempt stores says which
-- attempt it was, and what an attempt repeats replaces or is refused.
--
-- episodes.episode_index: the episode's index within its task, 0-based
-- (NULL only for rows stored before this version). At most one row per
-- (task_id, episode_index): the server replaces the row of an index that an
-- earlier attempt stored, in one transaction.
-- episodes.attempt: the task's attempt (tasks.attempts at the uploading
-- lease) that produced the episode; 0 for rows stored before this version.
-- episodes.reported: 1 once the episode's EpisodeResult event is in the
-- task's log (a second event of it is not appended).
-- task_events.attempt: the task's attempt when the event was appended (0
-- before its first lease; 0 for rows stored before this version).
-- tasks.last_epoch: the highest epoch of the task's EpochMetrics events
-- (NULL: none yet); an epoch at or below it is not appended again.

ALTER TABLE episodes ADD COLUMN episode_index INTEGER CHECK (episode_index IS NULL OR episode_index >= 0);
ALTER TABLE episodes ADD COLUMN attempt INTEGER NOT NULL DEFAULT 0 CHECK (attempt >= 0);
ALTER TABLE episodes ADD COLUMN reported INTEGER NOT NULL DEFAULT 0 CHECK (reported IN (0, 1));
CREATE UNIQUE INDEX episodes_task_index ON episodes (task_id, episode_index) WHERE episode_index IS NOT NULL;

ALTER TABLE task_events ADD COLUMN attempt INTEGER NOT NULL DEFAULT 0 CHECK (attempt >= 0);
ALTER TABLE tasks ADD COLUMN last_epoch INTEGER CHECK (last_epoch IS NULL OR last_epoch >= 0);

-- A task stores at most one model version (a re-leased training task's
-- next attempt gets the stored one back). A trigger rather than a unique
-- index, so that a database with rows stored before this version (which may
-- repeat a task) still migrates; no new row can repeat one.
CREATE TRIGGER model_versions_one_per_task BEFORE INSERT ON model_versions
WHEN NEW.task_id IS NOT NULL AND EXISTS (SELECT 1 FROM model_versions WHERE task_id = NEW.task_id)
BEGIN
    SELECT RAISE(ABORT, 'model_versions: the task already has a model version');
END;
