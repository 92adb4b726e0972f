-- Stability in daily production (issue 12): versioned installation settings and withdrawn
-- flights. Timestamps UTC ISO 8601 text.

-- Every version of an installation's settings as it was put, with who put it. The current
-- settings stay in `installations.settings`; this is the audit trail behind them.
create table installation_settings_history (
    installation text not null references installations (name),
    -- 1 for the first PUT, then one more per PUT.
    revision     integer not null,
    settings     text not null,
    -- The token's name, or "anonymous" on an open service.
    changed_by   text not null,
    changed_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    primary key (installation, revision)
);

-- Withdrawals of flights and their reversals: a history, rows are never updated; a flight is
-- withdrawn while its latest row has `withdrawn` = 1. A withdrawn flight keeps its document,
-- jobs and results (for audit) but is out of every statistic.
create table flight_withdrawals (
    id           integer primary key,
    flight       integer not null references flights (id),
    withdrawn    integer not null check (withdrawn in (0, 1)),
    reason       text not null,
    -- The flight that replaces this one (a corrected document posted under a new flight_id).
    superseded_by text,
    actor        text not null,
    at           text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
create index flight_withdrawals_by_flight on flight_withdrawals (flight, id);

-- A withdrawal changes the installation's report.
create trigger flight_withdrawals_insert after insert on flight_withdrawals begin
    insert into stability_versions (installation, version)
    select f.installation, 1 from flights f where f.id = new.flight
    on conflict (installation) do update set version = version + 1;
end;

-- Webhooks per installation (alerts): where to post, the HMAC-SHA256 key of the signature
-- header, which events, and the retry policy as data.
create table webhooks (
    id               integer primary key,
    installation     text not null references installations (name),
    url              text not null,
    -- The key of `X-Dgcal-Signature-256`; never served back after creation.
    secret           text not null,
    -- JSON array of event kinds (`day_flagged`, `change_point`, `recommendation_changed`,
    -- `job_failed`).
    events           text not null,
    -- Exponential backoff: the n-th retry waits initial · 2^(n−1), at most max_delay_ms.
    initial_delay_ms integer not null,
    max_delay_ms     integer not null,
    max_attempts     integer not null,
    active           integer not null default 1,
    created_by       text not null,
    created_at       text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
create index webhooks_by_installation on webhooks (installation) where active = 1;

-- The durable outbox: one row per (webhook, event), written in the transaction that decided
-- the event, so that a crash cannot lose one; delivered at least once (receivers deduplicate
-- by `X-Dgcal-Delivery`, the row id).
create table webhook_outbox (
    id           integer primary key,
    webhook      integer not null references webhooks (id),
    event        text not null,
    -- The JSON body as it is posted (and signed), byte for byte on every attempt.
    payload      text not null,
    state        text not null default 'pending'
                 check (state in ('pending', 'delivered', 'failed')),
    attempts     integer not null default 0,
    next_attempt_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    -- A dispatcher holds the row until then while it posts (another process skips it).
    leased_until text,
    last_error   text,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    delivered_at text
);
-- The dispatcher's hot predicate.
create index webhook_outbox_due on webhook_outbox (next_attempt_at) where state = 'pending';
create index webhook_outbox_by_webhook on webhook_outbox (webhook, id);

-- Every delivery attempt: the delivery log served by `GET …/webhooks/{id}/deliveries`.
create table webhook_attempts (
    id          integer primary key,
    outbox      integer not null references webhook_outbox (id),
    attempt     integer not null,
    at          text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    -- HTTP status, null where no response came (refused, timed out).
    status      integer,
    error       text,
    duration_ms integer not null
);
create index webhook_attempts_by_outbox on webhook_attempts (outbox, id);

-- Alerts already raised, so that re-analysing a day raises nothing twice: keys such as
-- `day_flagged/2026-12-01/cusum:boresight.kappa` or `job_failed/123`.
create table alerts_raised (
    installation text not null references installations (name),
    key          text not null,
    raised_at    text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    primary key (installation, key)
);
