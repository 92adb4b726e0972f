-- The native files a flight was converted from (issue 9, multipart ingest), kept for audit
-- byte for byte beside the flight/1 document that was made of them. Written in the flight's
-- own ingest transaction: a flight has all its sources or none.
create table flight_sources (
    flight    integer not null references flights (id),
    -- 0, 1, … in the order the parts were posted.
    position  integer not null,
    -- The multipart part's name: eo, measurements, control, camera, project, profile, geoid.
    role      text not null,
    file_name text not null,
    -- The format family the part was read as.
    format    text not null,
    bytes     blob not null,
    sha256    text not null,
    primary key (flight, position)
);
