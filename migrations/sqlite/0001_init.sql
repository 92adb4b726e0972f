-- dgcal's store: installations, the flights posted for them, the jobs that adjust them and
-- the results those jobs produced. Timestamps are UTC ISO 8601 text, days ISO dates.

-- One rigid camera + IMU mounting (flight-v1.md, `installation`).
create table installations (
    name        text primary key,
    description text,
    -- The installation's settings as PUT: default adjustment options, a priori sigmas,
    -- nominal camera (JSON, store::InstallationSettings).
    settings    text not null default '{}',
    -- The installation this one replaces (the seed paper's re-mounting of the IMU).
    supersedes  text references installations (name),
    created_at  text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at  text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- A posted flight document, kept byte for byte as received.
create table flights (
    id           integer primary key,
    installation text not null references installations (name),
    flight_id    text not null,
    day          text not null,
    angle_unit   text not null,
    document     blob not null,
    -- Lower-case hex SHA-256 of `document`: the same flight_id with another digest is a
    -- conflict, with the same digest a repeat.
    sha256       text not null,
    received_at  text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    unique (installation, flight_id)
);
create index flights_by_day on flights (installation, day);

-- One adjustment of one flight: the first on ingest, more on rerun.
create table jobs (
    id               integer primary key,
    flight           integer not null references flights (id),
    state            text not null default 'queued'
                     check (state in ('queued', 'running', 'succeeded', 'failed')),
    -- Claims so far, and the claims allowed while failures are retryable.
    attempts         integer not null default 0,
    max_attempts     integer not null,
    -- Adjustment options (JSON, flight-v1.md `adjustment`) that win over the document's
    -- own; null for the ingest job.
    options_override text,
    error            text,
    -- A retried job waits until then.
    run_after        text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    created_at       text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    started_at       text,
    finished_at      text
);
-- The claim's hot predicate.
create index jobs_queued on jobs (id) where state = 'queued';
create index jobs_by_flight on jobs (flight, id);

-- The product of a succeeded job. Columns hold what the reports query; `result` the whole
-- api-v1 document. Angles in the flight's `angle_unit` and, in the *_rad columns, radians.
create table results (
    id                     integer primary key,
    job                    integer not null unique references jobs (id),
    flight                 integer not null references flights (id),
    created_at             text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    angle_unit             text not null,
    converged              integer not null,
    iterations             integer not null,
    sigma0                 real not null,
    redundancy             integer not null,
    -- Boresight ω φ κ and σ; null where it was held (`boresight: none`).
    boresight_omega        real,
    boresight_phi          real,
    boresight_kappa        real,
    boresight_omega_sigma  real,
    boresight_phi_sigma    real,
    boresight_kappa_sigma  real,
    boresight_omega_rad    real,
    boresight_phi_rad      real,
    boresight_kappa_rad    real,
    boresight_omega_sigma_rad real,
    boresight_phi_sigma_rad   real,
    boresight_kappa_sigma_rad real,
    -- Block GNSS position offsets (m) where estimated.
    a0 real, a0_sigma real,
    b0 real, b0_sigma real,
    c0 real, c0_sigma real,
    -- STD of GNSS/INS minus control-only EO over the block (seed paper tables 2, 3).
    eo_std_x_m real, eo_std_y_m real, eo_std_z_m real,
    eo_std_omega real, eo_std_phi real, eo_std_kappa real,
    -- Check-point RMS (m): direct georeferencing (paper 4.3) and integrated orientation.
    dg_rms_x_m real, dg_rms_y_m real, dg_rms_z_m real,
    integrated_rms_x_m real, integrated_rms_y_m real, integrated_rms_z_m real,
    flagged_observations   integer not null,
    result                 text not null
);
create index results_by_flight on results (flight, id);
