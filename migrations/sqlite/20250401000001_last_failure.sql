-- switchpush's SQLite schema, version 4: a task remembers why its last
-- attempt ended without a result (issue 11, finding 1).
--
-- tasks.last_failure: why the task's most recent attempt that ended without
-- a result ended: its lease lapsed (no heartbeat from its worker), or its
-- worker process died (what the worker's supervisor reported: the signal or
-- exit code and the last lines it wrote). Empty while no attempt has ended
-- so. Kept after a later attempt succeeds, as history; a quarantined task's
-- error quotes it.

ALTER TABLE tasks ADD COLUMN last_failure TEXT NOT NULL DEFAULT '';
