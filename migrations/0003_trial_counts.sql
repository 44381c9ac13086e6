-- The number of trials of each scene, kept by triggers in the transaction that stores or
-- removes a trial (issue 13). `GET /v1/scenes/{scene}`, which robots and dashboards poll,
-- counted them with COUNT(*), a scan of the scene's index entries that grows with every trial:
-- 1.8-4.4 ms at 49,000 trials, on every poll, for as long as the service runs.
ALTER TABLE scenes ADD COLUMN trial_count INTEGER NOT NULL DEFAULT 0;

UPDATE scenes SET trial_count = (SELECT COUNT(*) FROM trials WHERE trials.scene_id = scenes.id);

CREATE TRIGGER trials_counted_in AFTER INSERT ON trials BEGIN
    UPDATE scenes SET trial_count = trial_count + 1 WHERE id = NEW.scene_id;
END;

CREATE TRIGGER trials_counted_out AFTER DELETE ON trials BEGIN
    UPDATE scenes SET trial_count = trial_count - 1 WHERE id = OLD.scene_id;
END;

CREATE TRIGGER trials_counted_moved AFTER UPDATE OF scene_id ON trials BEGIN
    UPDATE scenes SET trial_count = trial_count - 1 WHERE id = OLD.scene_id;
    UPDATE scenes SET trial_count = trial_count + 1 WHERE id = NEW.scene_id;
END;
