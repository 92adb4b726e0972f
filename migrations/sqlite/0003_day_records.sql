-- Fast stability reads (issues 3 and 4): the stability analysis's view of each result, so that
-- a report reads a few hundred bytes per day instead of decoding whole results and re-parsing
-- documents.

-- `stability::DayRecord` of a result, postcard-encoded in layout `format`
-- (`store::day_records::DAY_RECORD_FORMAT`); null where the boresight was held (nothing to
-- monitor). Derived data: rows of another format are rebuilt from `results` at start-up, as
-- are rows missing for results from before this migration. Its DG forecast (seed paper
-- table 5: `dg_forecast_rms_m` and the `dg_forecast_boresight_rad` it applied) is written into
-- it by the background refresher. A table of its own rather than a column of `results`: a
-- column behind the result JSON would be read through that row's overflow pages.
create table day_records (
    result integer primary key references results (id),
    format integer not null,
    record blob
);

-- A counter per installation that moves with every change its stability report depends on:
-- day records (new results, forecasts), imports, reviews, events. Readers keep an analysed
-- report while the counter stands still; triggers keep it right whichever process writes.
create table stability_versions (
    installation text primary key references installations (name),
    version      integer not null
);

create trigger day_records_insert after insert on day_records begin
    insert into stability_versions (installation, version)
    select f.installation, 1 from results r join flights f on f.id = r.flight
    where r.id = new.result
    on conflict (installation) do update set version = version + 1;
end;
create trigger day_records_update after update on day_records begin
    insert into stability_versions (installation, version)
    select f.installation, 1 from results r join flights f on f.id = r.flight
    where r.id = new.result
    on conflict (installation) do update set version = version + 1;
end;
create trigger calibration_imports_insert after insert on calibration_imports begin
    insert into stability_versions (installation, version) values (new.installation, 1)
    on conflict (installation) do update set version = version + 1;
end;
create trigger calibration_imports_update after update on calibration_imports begin
    insert into stability_versions (installation, version) values (new.installation, 1)
    on conflict (installation) do update set version = version + 1;
end;
create trigger calibration_imports_delete after delete on calibration_imports begin
    insert into stability_versions (installation, version) values (old.installation, 1)
    on conflict (installation) do update set version = version + 1;
end;
create trigger day_reviews_insert after insert on day_reviews begin
    insert into stability_versions (installation, version) values (new.installation, 1)
    on conflict (installation) do update set version = version + 1;
end;
create trigger events_insert after insert on events begin
    insert into stability_versions (installation, version) values (new.installation, 1)
    on conflict (installation) do update set version = version + 1;
end;
-- The installation's settings say what the recommendation includes.
create trigger installations_update after update on installations begin
    insert into stability_versions (installation, version) values (new.name, 1)
    on conflict (installation) do update set version = version + 1;
end;
