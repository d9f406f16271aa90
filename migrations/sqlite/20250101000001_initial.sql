-- switchpush's SQLite schema, version 1. The schema lives only in this
-- folder; the server applies it at start (sqlx::migrate!).
--
-- Conventions: ids are UUIDv7 text (time-ordered); times are Unix
-- milliseconds; JSON documents are TEXT; booleans are 0/1; enums are the
-- lower-case names the store uses (e.g. 'queued', 'live_episode').

-- An object name. Its versions are in object_versions; builtin marks the
-- four paper objects, inserted by the server at first open.
CREATE TABLE objects (
    name TEXT PRIMARY KEY NOT NULL,
    builtin INTEGER NOT NULL DEFAULT 0 CHECK (builtin IN (0, 1)),
    latest_version INTEGER NOT NULL CHECK (latest_version >= 1),
    created_ms INTEGER NOT NULL
);

-- One immutable version of an object: its switchpush_core::ObjectSpec as JSON.
CREATE TABLE object_versions (
    name TEXT NOT NULL REFERENCES objects (name),
    version INTEGER NOT NULL CHECK (version >= 1),
    spec_json TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    PRIMARY KEY (name, version)
);

-- Workers that have leased or heartbeated.
CREATE TABLE workers (
    id TEXT PRIMARY KEY NOT NULL,
    first_seen_ms INTEGER NOT NULL,
    last_seen_ms INTEGER NOT NULL
);

-- Training, evaluation and live-episode tasks and their lease.
CREATE TABLE tasks (
    id TEXT PRIMARY KEY NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('train', 'evaluate', 'live_episode')),
    state TEXT NOT NULL CHECK (state IN ('queued', 'leased', 'running', 'succeeded', 'failed', 'cancelled')),
    -- The normalised spec (object version resolved) as JSON.
    spec_json TEXT NOT NULL,
    object TEXT NOT NULL,
    object_version INTEGER NOT NULL,
    -- Times the task was leased.
    attempts INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    worker_id TEXT REFERENCES workers (id),
    -- The current lease (or, once final, the lease that completed it).
    lease_id TEXT UNIQUE,
    lease_expires_ms INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    error TEXT NOT NULL DEFAULT '',
    result_json TEXT NOT NULL DEFAULT '',
    model_version TEXT REFERENCES model_versions (id),
    idempotency_key TEXT UNIQUE,
    created_ms INTEGER NOT NULL,
    updated_ms INTEGER NOT NULL,
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
CREATE INDEX tasks_queue ON tasks (state, created_ms, id);
CREATE INDEX tasks_newest ON tasks (created_ms DESC, id DESC);
CREATE INDEX tasks_lease_expiry ON tasks (lease_expires_ms) WHERE lease_id IS NOT NULL;

-- Every lease ever granted, so that a stale lease can be told from an
-- unknown one.
CREATE TABLE leases (
    id TEXT PRIMARY KEY NOT NULL,
    task_id TEXT NOT NULL REFERENCES tasks (id),
    worker_id TEXT NOT NULL REFERENCES workers (id),
    lease_seconds INTEGER NOT NULL CHECK (lease_seconds > 0),
    created_ms INTEGER NOT NULL
);
CREATE INDEX leases_task ON leases (task_id);

-- A task's progress events, numbered 1, 2, ... per task.
CREATE TABLE task_events (
    task_id TEXT NOT NULL REFERENCES tasks (id),
    seq INTEGER NOT NULL CHECK (seq >= 1),
    unix_ms INTEGER NOT NULL,
    payload_json TEXT NOT NULL,
    PRIMARY KEY (task_id, seq)
);

-- A model: the versions trained for one object with one method.
CREATE TABLE models (
    id TEXT PRIMARY KEY NOT NULL,
    object TEXT NOT NULL REFERENCES objects (name),
    method TEXT NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp')),
    created_ms INTEGER NOT NULL,
    UNIQUE (object, method)
);

-- A trained model version: the model file (weights and metadata) as a blob
-- with its sha256, and its lineage.
CREATE TABLE model_versions (
    id TEXT PRIMARY KEY NOT NULL,
    model_id TEXT NOT NULL REFERENCES models (id),
    object TEXT NOT NULL,
    object_version INTEGER NOT NULL,
    method TEXT NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp')),
    -- u64 stored bit for bit as i64.
    seed INTEGER NOT NULL,
    hyperparameters_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    parent_id TEXT REFERENCES model_versions (id),
    weights BLOB NOT NULL,
    sha256 TEXT NOT NULL CHECK (length(sha256) = 64),
    size_bytes INTEGER NOT NULL CHECK (size_bytes >= 0),
    task_id TEXT REFERENCES tasks (id),
    created_ms INTEGER NOT NULL,
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
CREATE INDEX model_versions_object ON model_versions (object, created_ms DESC);
CREATE INDEX model_versions_task ON model_versions (task_id);

-- Per-object aliases ("production", ...) of model versions.
CREATE TABLE model_aliases (
    object TEXT NOT NULL REFERENCES objects (name),
    alias TEXT NOT NULL,
    model_version TEXT NOT NULL REFERENCES model_versions (id),
    updated_ms INTEGER NOT NULL,
    PRIMARY KEY (object, alias)
);

-- Simulated or live episodes with their metrics and trajectory.
CREATE TABLE episodes (
    id TEXT PRIMARY KEY NOT NULL,
    task_id TEXT NOT NULL REFERENCES tasks (id),
    object TEXT NOT NULL,
    object_version INTEGER NOT NULL,
    live INTEGER NOT NULL CHECK (live IN (0, 1)),
    success INTEGER NOT NULL CHECK (success IN (0, 1)),
    metrics_json TEXT NOT NULL,
    trajectory_json TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
CREATE INDEX episodes_task ON episodes (task_id);

-- The last training checkpoint of a task (replaced on each upload).
CREATE TABLE checkpoints (
    task_id TEXT PRIMARY KEY NOT NULL REFERENCES tasks (id),
    epoch INTEGER NOT NULL CHECK (epoch >= 0),
    data BLOB NOT NULL,
    updated_ms INTEGER NOT NULL
);
