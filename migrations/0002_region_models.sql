-- Models stored per region (issue 13). A scene's model is now one head row (region -1: the
-- learner's parameters, scaling, region tree and bounded histories) plus one row per region
-- (quantizers, machines, reward history and the ids of the trials it learns from), each
-- versioned with the training run that wrote it. The trials table is the only copy of the
-- trials.
--
-- Rows of the earlier single-row format held the whole learner, every trial's features
-- included; they cannot be split without the code that wrote them, so their scenes are
-- relearnt from the stored trials: a `rebuild` row is queued, and the old rows go.

-- A rebuild reads the trials its queue covers in pages, by trial.
CREATE INDEX training_queue_by_trial ON training_queue(trial_id);

INSERT INTO training_queue (scene_id, region, reason, enqueued_ms)
SELECT DISTINCT scene_id, 0, 'rebuild', CAST(strftime('%s', 'now') AS INTEGER) * 1000
FROM models WHERE format = 'pushlearn-learner-v1+msgpack';

DELETE FROM models WHERE format = 'pushlearn-learner-v1+msgpack';
