-- switchpush's SQLite schema, version 5: a checkpoint may be kept in the
-- object-store directory (issue 15; server/src/store/blobs.rs).
--
-- checkpoints.sha256: the sha256 of a checkpoint kept as a file of that
-- name in the directory, its data then empty; '' for one kept in data.
-- checkpoints.size_bytes: the checkpoint's size (0 for rows stored before
-- this version). Model versions need no change: a version whose weights
-- are in the directory has an empty weights blob beside its sha256 and
-- size_bytes.

ALTER TABLE checkpoints ADD COLUMN sha256 TEXT NOT NULL DEFAULT '';
ALTER TABLE checkpoints ADD COLUMN size_bytes INTEGER NOT NULL DEFAULT 0 CHECK (size_bytes >= 0);
