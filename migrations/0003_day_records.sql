-- Fast stability reads (issues 3 and 4): the stability analysis's view of each result, so that
-- a report reads a kilobyte per day instead of decoding whole results and re-parsing documents.

-- `stability::DayRecord` of a result as JSON; the JSON text `null` where the boresight was
-- held (nothing to monitor). Its DG forecast (seed paper table 5: `dg_forecast_rms_m` and the
-- `dg_forecast_boresight_rad` it applied) is written into it by the background refresher.
-- A table of its own rather than a column of `results`: a column behind the result JSON would
-- be read through that row's overflow pages. Results from before this migration get theirs at
-- start-up.
create table day_records (
    result integer primary key references results (id),
    record text not null
);
