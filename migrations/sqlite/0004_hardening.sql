-- Hardening (issue 11): crash attribution, transient storage failures, the database's
-- identity and a row for the readiness write probe.

-- Set when the process ended while this job ran beside others: it runs alone next time, so
-- that a job that kills the process is told apart from crashes that merely coincided.
alter table jobs add column suspect integer not null default 0;
-- Storage failures (disk full, read-only, busy) met by this job; they delay it without
-- using up attempts.
alter table jobs add column transient_failures integer not null default 0;

-- The database's identity, written once; the data directory's marker file names it, so a
-- deleted or replaced database is recognised at start-up.
create table service_identity (
    id         integer primary key check (id = 1),
    uuid       text not null,
    created_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
insert into service_identity (id, uuid) values (1, lower(hex(randomblob(16))));

-- One row the readiness probe rewrites: proof that the database can still be written.
create table write_probe (
    id integer primary key check (id = 1),
    at text not null
);
insert into write_probe (id, at) values (1, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'));
