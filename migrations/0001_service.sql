-- The service's durable state. Times are unix milliseconds (INTEGER) so the worker's
-- debounce arithmetic needs no date parsing.

CREATE TABLE scenes (
    id            INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL UNIQUE,
    object_kind   TEXT    NOT NULL,
    -- Per-scene settings as a JSON object (action space, learner parameters, ...).
    settings      TEXT    NOT NULL DEFAULT '{}',
    -- Normalisation statistics as a JSON blob; NULL until the learner has fitted them.
    normalisation TEXT,
    created_ms    INTEGER NOT NULL
);

CREATE TABLE trials (
    id         INTEGER PRIMARY KEY,
    scene_id   INTEGER NOT NULL REFERENCES scenes(id),
    -- The region the trial was routed to when it arrived (0 = the root of the region tree).
    region     INTEGER NOT NULL,
    steps      INTEGER NOT NULL,
    -- The trial as canonical JSON (serde_json of pushlearn::trial::Trial).
    body       TEXT    NOT NULL,
    created_ms INTEGER NOT NULL
);
CREATE INDEX trials_by_scene ON trials(scene_id, id);

CREATE TABLE idempotency_keys (
    scene_id   INTEGER NOT NULL REFERENCES scenes(id),
    key        TEXT    NOT NULL,
    trial_id   INTEGER NOT NULL REFERENCES trials(id),
    created_ms INTEGER NOT NULL,
    PRIMARY KEY (scene_id, key)
);

CREATE TABLE training_runs (
    id            INTEGER PRIMARY KEY,
    scene_id      INTEGER NOT NULL REFERENCES scenes(id),
    region        INTEGER NOT NULL,
    items         INTEGER NOT NULL,
    started_ms    INTEGER NOT NULL,
    finished_ms   INTEGER NOT NULL,
    -- 'ok' or 'failed'
    outcome       TEXT    NOT NULL,
    message       TEXT,
    -- The model version the run produced, if it produced one.
    model_version INTEGER
);

-- Pending work. A row is written in the same transaction as its trial, so acknowledged work
-- survives a crash; it is closed (done_ms set) in the same transaction as the model it fed.
CREATE TABLE training_queue (
    id          INTEGER PRIMARY KEY,
    scene_id    INTEGER NOT NULL REFERENCES scenes(id),
    region      INTEGER NOT NULL,
    -- NULL for work that is not tied to one trial (a retrain request).
    trial_id    INTEGER REFERENCES trials(id),
    reason      TEXT    NOT NULL,
    enqueued_ms INTEGER NOT NULL,
    attempts    INTEGER NOT NULL DEFAULT 0,
    -- Earliest time of the next attempt after a failure.
    not_before_ms INTEGER NOT NULL DEFAULT 0,
    done_ms     INTEGER,
    -- 'ok' or 'failed' once done.
    outcome     TEXT,
    run_id      INTEGER REFERENCES training_runs(id)
);
CREATE INDEX training_queue_pending ON training_queue(done_ms, scene_id, region);

-- Learnt models, one row per (scene, region, version). Written by the training worker in the
-- same transaction that closes the queue rows the model was trained on: never half-written.
CREATE TABLE models (
    scene_id   INTEGER NOT NULL REFERENCES scenes(id),
    region     INTEGER NOT NULL,
    version    INTEGER NOT NULL,
    -- What `blob` holds, e.g. 'pushlearn-region-v1+json'; lets a loader refuse old formats.
    format     TEXT    NOT NULL,
    blob       BLOB    NOT NULL,
    created_ms INTEGER NOT NULL,
    PRIMARY KEY (scene_id, region, version)
);
