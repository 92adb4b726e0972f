-- Long-term stability (issue 4): calibrations imported from other software, reviewers'
-- decisions, maintenance events and the recommendations the service issued. Angles in radians,
-- timestamps UTC ISO 8601 text, days ISO dates.

-- One imported calibration day (`POST …/calibrations`). Re-importing the same
-- (installation, day, source, flight_id) replaces the row: imports are idempotent.
create table calibration_imports (
    id                  integer primary key,
    installation        text not null references installations (name),
    day                 text not null,
    -- Null where the import names no flight.
    flight_id           text,
    source              text not null,
    -- The unit the figures arrived in (the columns below are radians and metres).
    angle_unit          text not null,
    boresight_omega_rad real not null,
    boresight_phi_rad   real not null,
    boresight_kappa_rad real not null,
    boresight_omega_sigma_rad real,
    boresight_phi_sigma_rad   real,
    boresight_kappa_sigma_rad real,
    -- STD of GNSS/INS minus control-only EO (seed paper tables 2 and 3).
    eo_std_x_m real, eo_std_y_m real, eo_std_z_m real,
    eo_std_omega_rad real, eo_std_phi_rad real, eo_std_kappa_rad real,
    -- Check-point RMS of direct georeferencing with the day's own calibration.
    check_rms_x_m real, check_rms_y_m real, check_rms_z_m real,
    -- Check-point RMS with the long-term calibration, where the import states it (table 5).
    dg_forecast_x_m real, dg_forecast_y_m real, dg_forecast_z_m real,
    imported_at         text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
-- NULL flight ids are distinct in a plain unique constraint: index the coalesced key.
create unique index calibration_imports_key
    on calibration_imports (installation, day, source, coalesce(flight_id, ''));

-- A reviewer's decision on a day. A history: rows are never updated, the latest decides.
create table day_reviews (
    id           integer primary key,
    installation text not null references installations (name),
    day          text not null,
    excluded     integer not null,
    reason       text not null,
    -- The token's name, or "anonymous" on an open service.
    reviewer     text not null,
    at           text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
create index day_reviews_by_installation on day_reviews (installation, day, id);

-- A maintenance event; `segments` = the calibration changed on `day`.
create table events (
    id           integer primary key,
    installation text not null references installations (name),
    day          text not null,
    kind         text not null,
    note         text not null,
    segments     integer not null,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
create index events_by_installation on events (installation, day);

-- The recommended calibration as issued: a row whenever it changed, so that "which calibration
-- was recommended on date D" has the answer that was given at the time.
create table recommendations (
    id                  integer primary key,
    installation        text not null references installations (name),
    -- The last calibration day the recommendation had seen.
    as_of_day           text,
    issued_at           text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    segment             integer not null,
    -- Null where no accepted day backs a recommendation.
    boresight_omega_rad real,
    boresight_phi_rad   real,
    boresight_kappa_rad real,
    boresight_omega_sigma_rad real,
    boresight_phi_sigma_rad   real,
    boresight_kappa_sigma_rad real,
    -- The report's `recommended` object (in the report's unit) and its unit.
    angle_unit          text not null,
    recommended         text not null,
    -- The accepted days it rests on (JSON array of ISO dates).
    days                text not null
);
create index recommendations_by_installation on recommendations (installation, id);
