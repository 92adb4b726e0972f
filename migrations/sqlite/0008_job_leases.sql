-- Scale-out (issue 13): a running job is leased to the process that claimed it. The owner
-- renews the lease while it runs; once it lapses any instance may take the job back. SQLite
-- has one process per database, which at start-up re-queues every running job as before.
alter table jobs add column lease_owner text;
alter table jobs add column lease_until text;
-- The sweep's predicate.
create index jobs_running on jobs (lease_until) where state = 'running';
