-- Trainer workers (issue 14): runs that `dyad comms worker` processes claim from this store.
-- executor: 'service' when the jobs service trains the run itself (today's default), 'workers'
-- when it only queues the run for workers. A worker claims a run by setting owner and a lease
-- (lease_until, milliseconds since the Unix epoch by the database's clock), renews the lease
-- by heartbeat, and records the end with an update conditional on still being the owner.
-- A run whose lease has expired is claimed again by another worker (attempts counts claims)
-- and resumes from its checkpoint. cancel is 1 once CancelRun asked the owner to stop.
ALTER TABLE runs ADD COLUMN executor TEXT NOT NULL DEFAULT 'service'
    CHECK (executor IN ('service', 'workers'));
ALTER TABLE runs ADD COLUMN owner TEXT;
ALTER TABLE runs ADD COLUMN lease_until INTEGER;
ALTER TABLE runs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0);
ALTER TABLE runs ADD COLUMN cancel INTEGER NOT NULL DEFAULT 0 CHECK (cancel IN (0, 1));

-- What a worker's claim scans: the workers' runs by state, oldest first.
CREATE INDEX runs_for_workers ON runs (executor, state, created_at);
