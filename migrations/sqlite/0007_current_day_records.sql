-- The current day record of every flight (issue 12, the ten-year report's read): the record of
-- the flight's latest result, and whether the flight is withdrawn, kept by the triggers below,
-- so that a report reads one index range instead of searching results, day records and
-- withdrawals for every flight (8 ms → 1.3 ms for 3650 flights in the sqlite3 shell).
create table current_day_records (
    flight       integer primary key references flights (id),
    installation text not null,
    result       integer not null,
    format       integer not null,
    record       blob,
    withdrawn    integer not null default 0
);
create index current_day_records_by_installation on current_day_records (installation, flight);
create index current_day_records_by_result on current_day_records (result);

insert into current_day_records (flight, installation, result, format, record, withdrawn)
select f.id, f.installation, k.result, k.format, k.record,
       coalesce((select w.withdrawn from flight_withdrawals w
                 where w.flight = f.id order by w.id desc limit 1), 0)
from flights f
join day_records k on k.result = (select max(id) from results where flight = f.id);

-- A day record of the flight's latest result becomes current (the backfill also writes records
-- of older results: those are not).
create trigger current_day_records_insert after insert on day_records
when new.result = (select max(r.id) from results r
                   where r.flight = (select flight from results where id = new.result))
begin
    insert into current_day_records (flight, installation, result, format, record, withdrawn)
    select r.flight, f.installation, new.result, new.format, new.record,
           coalesce((select w.withdrawn from flight_withdrawals w
                     where w.flight = r.flight order by w.id desc limit 1), 0)
    from results r join flights f on f.id = r.flight
    where r.id = new.result
    on conflict (flight) do update
        set result = excluded.result, format = excluded.format, record = excluded.record;
end;
create trigger current_day_records_update after update on day_records begin
    update current_day_records set format = new.format, record = new.record
    where result = new.result;
end;
create trigger current_day_records_delete after delete on day_records begin
    delete from current_day_records where result = old.result;
end;
-- The latest withdrawal row decides.
create trigger current_day_records_withdrawal after insert on flight_withdrawals begin
    update current_day_records set withdrawn = new.withdrawn where flight = new.flight;
end;
