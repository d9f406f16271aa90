-- switchpush's PostgreSQL schema, version 1. It is equal in meaning to the
-- SQLite schema's versions 1-4 (migrations/sqlite) plus the table rebuild
-- that lets models.method and model_versions.method be 'ddpg_her'
-- (server/src/store/rebuild.rs): the same tables, columns in the same order
-- with the same names, the same CHECK, UNIQUE and FOREIGN KEY constraints,
-- defaults and indexes. Every later schema change adds a migration to both
-- folders, with the same meaning. The server applies it at start
-- (sqlx::migrate!).
--
-- Conventions: ids are UUIDv7 text (time-ordered); times are Unix
-- milliseconds; JSON documents are TEXT; booleans are 0/1; enums are the
-- lower-case names the store uses (e.g. 'queued', 'live_episode').
-- Dialect: every integer is BIGINT (the store decodes every integer as
-- i64), 0/1 flags included; blobs are BYTEA. SQLite's trigger
-- model_versions_one_per_task is a partial unique index here (a
-- PostgreSQL database has no rows from before SQLite's version 3). Every
-- text column is COLLATE "C": it compares and sorts byte by byte, as
-- SQLite does, whatever locale the database was created with (listings by
-- name and page tokens order the same on both).

-- An object name. Its versions are in object_versions; builtin marks the
-- four paper objects, inserted by the server at first open.
CREATE TABLE objects (
    name TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    builtin BIGINT NOT NULL DEFAULT 0 CHECK (builtin IN (0, 1)),
    latest_version BIGINT NOT NULL CHECK (latest_version >= 1),
    created_ms BIGINT NOT NULL
);

-- One immutable version of an object: its switchpush_core::ObjectSpec as JSON.
CREATE TABLE object_versions (
    name TEXT COLLATE "C" NOT NULL REFERENCES objects (name),
    version BIGINT NOT NULL CHECK (version >= 1),
    spec_json TEXT COLLATE "C" NOT NULL,
    created_ms BIGINT NOT NULL,
    PRIMARY KEY (name, version)
);

-- Workers that have leased or heartbeated.
CREATE TABLE workers (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    first_seen_ms BIGINT NOT NULL,
    last_seen_ms BIGINT NOT NULL
);

-- Training, evaluation and live-episode tasks and their lease.
-- model_version's foreign key to model_versions is added below, once that
-- table exists (the two tables refer to each other).
CREATE TABLE tasks (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    kind TEXT COLLATE "C" NOT NULL CHECK (kind IN ('train', 'evaluate', 'live_episode')),
    state TEXT COLLATE "C" NOT NULL CHECK (state IN ('queued', 'leased', 'running', 'succeeded', 'failed', 'cancelled')),
    -- The normalised spec (object version resolved) as JSON.
    spec_json TEXT COLLATE "C" NOT NULL,
    object TEXT COLLATE "C" NOT NULL,
    object_version BIGINT NOT NULL,
    -- Times the task was leased.
    attempts BIGINT NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    worker_id TEXT COLLATE "C" REFERENCES workers (id),
    -- The current lease (or, once final, the lease that completed it).
    lease_id TEXT COLLATE "C" UNIQUE,
    lease_expires_ms BIGINT,
    cancel_requested BIGINT NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    error TEXT COLLATE "C" NOT NULL DEFAULT '',
    result_json TEXT COLLATE "C" NOT NULL DEFAULT '',
    model_version TEXT COLLATE "C",
    idempotency_key TEXT COLLATE "C" UNIQUE,
    created_ms BIGINT NOT NULL,
    updated_ms BIGINT NOT NULL,
    -- The highest epoch of the task's EpochMetrics events (NULL: none yet);
    -- an epoch at or below it is not appended again.
    last_epoch BIGINT CHECK (last_epoch IS NULL OR last_epoch >= 0),
    -- Why the task's most recent attempt that ended without a result ended
    -- (its lease lapsed, or its worker process died); empty while none has.
    last_failure TEXT COLLATE "C" NOT NULL DEFAULT '',
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
CREATE INDEX tasks_queue ON tasks (state, created_ms, id);
CREATE INDEX tasks_newest ON tasks (created_ms DESC, id DESC);
CREATE INDEX tasks_lease_expiry ON tasks (lease_expires_ms) WHERE lease_id IS NOT NULL;

-- Every lease ever granted, so that a stale lease can be told from an
-- unknown one.
CREATE TABLE leases (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    task_id TEXT COLLATE "C" NOT NULL REFERENCES tasks (id),
    worker_id TEXT COLLATE "C" NOT NULL REFERENCES workers (id),
    lease_seconds BIGINT NOT NULL CHECK (lease_seconds > 0),
    created_ms BIGINT NOT NULL
);
CREATE INDEX leases_task ON leases (task_id);

-- A task's progress events, numbered 1, 2, ... per task. attempt: the
-- task's attempt when the event was appended (0 before its first lease).
CREATE TABLE task_events (
    task_id TEXT COLLATE "C" NOT NULL REFERENCES tasks (id),
    seq BIGINT NOT NULL CHECK (seq >= 1),
    unix_ms BIGINT NOT NULL,
    payload_json TEXT COLLATE "C" NOT NULL,
    attempt BIGINT NOT NULL DEFAULT 0 CHECK (attempt >= 0),
    PRIMARY KEY (task_id, seq)
);

-- A model: the versions trained for one object with one method.
CREATE TABLE models (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    object TEXT COLLATE "C" NOT NULL REFERENCES objects (name),
    method TEXT COLLATE "C" NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp', 'ddpg_her')),
    created_ms BIGINT NOT NULL,
    UNIQUE (object, method)
);

-- A trained model version: the model file (weights and metadata) as a blob
-- with its sha256, and its lineage.
CREATE TABLE model_versions (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    model_id TEXT COLLATE "C" NOT NULL REFERENCES models (id),
    object TEXT COLLATE "C" NOT NULL,
    object_version BIGINT NOT NULL,
    method TEXT COLLATE "C" NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp', 'ddpg_her')),
    -- u64 stored bit for bit as i64.
    seed BIGINT NOT NULL,
    hyperparameters_json TEXT COLLATE "C" NOT NULL,
    metrics_json TEXT COLLATE "C" NOT NULL,
    parent_id TEXT COLLATE "C" REFERENCES model_versions (id),
    weights BYTEA NOT NULL,
    sha256 TEXT COLLATE "C" NOT NULL CHECK (length(sha256) = 64),
    size_bytes BIGINT NOT NULL CHECK (size_bytes >= 0),
    task_id TEXT COLLATE "C" REFERENCES tasks (id),
    created_ms BIGINT NOT NULL,
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
CREATE INDEX model_versions_object ON model_versions (object, created_ms DESC);
CREATE INDEX model_versions_task ON model_versions (task_id);
-- A task stores at most one model version (a re-leased training task's
-- next attempt gets the stored one back).
CREATE UNIQUE INDEX model_versions_one_per_task ON model_versions (task_id) WHERE task_id IS NOT NULL;

ALTER TABLE tasks ADD FOREIGN KEY (model_version) REFERENCES model_versions (id);

-- Per-object aliases ("production", ...) of model versions.
CREATE TABLE model_aliases (
    object TEXT COLLATE "C" NOT NULL REFERENCES objects (name),
    alias TEXT COLLATE "C" NOT NULL,
    model_version TEXT COLLATE "C" NOT NULL REFERENCES model_versions (id),
    updated_ms BIGINT NOT NULL,
    PRIMARY KEY (object, alias)
);

-- Simulated or live episodes with their metrics and trajectory.
--
-- cell_id: the cell that ran a live episode ('' for a simulated one).
-- abort_reason: why a live episode was aborted ('' when it was not).
-- trajectory_points: the number of points in trajectory_json's
-- "trajectory" (so a listing need not read the trajectory).
-- episode_index: the episode's index within its task, 0-based; at most one
-- row per (task_id, episode_index): the server replaces the row of an index
-- that an earlier attempt stored, in one transaction. (SQLite allows NULL
-- for rows stored before its version 3; so does this column.)
-- attempt: the task's attempt (tasks.attempts at the uploading lease) that
-- produced the episode.
-- reported: 1 once the episode's EpisodeResult event is in the task's log.
CREATE TABLE episodes (
    id TEXT COLLATE "C" PRIMARY KEY NOT NULL,
    task_id TEXT COLLATE "C" NOT NULL REFERENCES tasks (id),
    object TEXT COLLATE "C" NOT NULL,
    object_version BIGINT NOT NULL,
    live BIGINT NOT NULL CHECK (live IN (0, 1)),
    success BIGINT NOT NULL CHECK (success IN (0, 1)),
    metrics_json TEXT COLLATE "C" NOT NULL,
    trajectory_json TEXT COLLATE "C" NOT NULL,
    created_ms BIGINT NOT NULL,
    cell_id TEXT COLLATE "C" NOT NULL DEFAULT '',
    abort_reason TEXT COLLATE "C" NOT NULL DEFAULT '',
    trajectory_points BIGINT NOT NULL DEFAULT 0 CHECK (trajectory_points >= 0),
    episode_index BIGINT CHECK (episode_index IS NULL OR episode_index >= 0),
    attempt BIGINT NOT NULL DEFAULT 0 CHECK (attempt >= 0),
    reported BIGINT NOT NULL DEFAULT 0 CHECK (reported IN (0, 1)),
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
-- ListEpisodes: a task's episodes oldest first (created_ms, id).
CREATE INDEX episodes_task ON episodes (task_id, created_ms, id);
CREATE UNIQUE INDEX episodes_task_index ON episodes (task_id, episode_index) WHERE episode_index IS NOT NULL;

-- The last training checkpoint of a task (replaced on each upload).
CREATE TABLE checkpoints (
    task_id TEXT COLLATE "C" PRIMARY KEY NOT NULL REFERENCES tasks (id),
    epoch BIGINT NOT NULL CHECK (epoch >= 0),
    data BYTEA NOT NULL,
    updated_ms BIGINT NOT NULL
);
