-- Run once by the postgres image on an empty data volume (/docker-entrypoint-initdb.d/):
-- a database per store beside `records` (POSTGRES_DB), since each store's migrator keeps its
-- own _sqlx_migrations table and the stores' schemas are independent.
CREATE DATABASE tasks OWNER dyad;
CREATE DATABASE gait OWNER dyad;
CREATE DATABASE comms OWNER dyad;
