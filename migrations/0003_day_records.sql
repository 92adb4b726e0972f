-- Fast stability reads (issues 3 and 4): the stability analysis's view of each result, written
-- with the result, and the DG forecast (seed paper table 5) of each result with the calibration
-- it applied, kept current in the background instead of re-parsing documents on every read.

-- `stability::DayRecord` as JSON (a few hundred bytes instead of the whole result); the JSON
-- text `null` where the boresight was held (nothing to monitor). SQL NULL on rows written
-- before this migration: the service fills them in at start-up.
alter table results add column day_record text;

-- The DG forecast of one result: its ground points intersected forward from the GNSS/INS
-- exterior orientation corrected by `boresight_*_rad`, the long-term calibration of the
-- result's segment when it was computed. RMS null where no ground point could be intersected.
create table dg_forecasts (
    result              integer primary key references results (id),
    boresight_omega_rad real not null,
    boresight_phi_rad   real not null,
    boresight_kappa_rad real not null,
    rms_x_m real, rms_y_m real, rms_z_m real,
    points              integer not null,
    computed_at         text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
