-- switchpush's SQLite schema, version 2: what an episode record needs for
-- live episodes, and the index that pages a task's episodes in order.
--
-- cell_id: the cell that ran a live episode ('' for a simulated one).
-- abort_reason: why a live episode was aborted ('' when it was not).
-- trajectory_points: the number of points in trajectory_json's
-- "trajectory" (so a listing need not read the trajectory).

ALTER TABLE episodes ADD COLUMN cell_id TEXT NOT NULL DEFAULT '';
ALTER TABLE episodes ADD COLUMN abort_reason TEXT NOT NULL DEFAULT '';
ALTER TABLE episodes ADD COLUMN trajectory_points INTEGER NOT NULL DEFAULT 0 CHECK (trajectory_points >= 0);

-- ListEpisodes: a task's episodes oldest first (created_ms, id).
DROP INDEX episodes_task;
CREATE INDEX episodes_task ON episodes (task_id, created_ms, id);
