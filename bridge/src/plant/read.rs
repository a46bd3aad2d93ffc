//! Reading the plant database for the plant page (`tcpcal plant`): in a read-only
//! transaction, so the page can never change what the cells wrote.

use serde::Serialize;
use tokio_postgres::Client;

use super::schema::{self, PLANT_SCHEMA_VERSION, PlantError};
use super::url::PlantDb;
use tcpcal_protocol::{ToolInfo, ToolRecord};

/// A cell as the plant knows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantCell {
    /// Its name.
    pub name: String,
    /// The robot model it runs.
    pub robot_model: String,
    /// The bridge version that last wrote.
    pub software: String,
    /// When its bridge last connected or said it was alive, Unix microseconds.
    pub last_seen_us: i64,
}

/// A tool of a cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantTool {
    /// The cell.
    pub cell: String,
    /// The tool as the cell's library has it.
    pub tool: ToolInfo,
}

/// A record of a cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantRecord {
    /// The cell.
    pub cell: String,
    /// Its globally unique id.
    pub uid: String,
    /// The record (its `id` is its row id in the cell's own file).
    pub record: ToolRecord,
}

/// Everything the plant page shows (the records oldest first).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PlantSnapshot {
    /// The cells, by name.
    pub cells: Vec<PlantCell>,
    /// Their tools, by cell and slot.
    pub tools: Vec<PlantTool>,
    /// Their records, oldest first.
    pub records: Vec<PlantRecord>,
}

/// Connects for reading (every transaction read-only).
pub async fn connect_reader(db: &PlantDb) -> Result<Client, PlantError> {
    let client = schema::connect(db).await?;
    client
        .batch_execute("SET default_transaction_read_only = on")
        .await
        .map_err(|e| PlantError::of(db, &e))?;
    Ok(client)
}

/// What the plant holds now; an empty snapshot when no bridge created the schema yet.
pub async fn snapshot(client: &mut Client, db: &PlantDb) -> Result<PlantSnapshot, PlantError> {
    let err = |e: tokio_postgres::Error| PlantError::of(db, &e);
    let found = schema::version(client, db).await?;
    if found == 0 {
        return Ok(PlantSnapshot::default());
    }
    if found > PLANT_SCHEMA_VERSION {
        return Err(PlantError::NewerSchema {
            shown: db.shown.clone(),
            found,
        });
    }
    let tx = client
        .build_transaction()
        .read_only(true)
        .start()
        .await
        .map_err(err)?;
    let cells = tx
        .query(
            "SELECT name, robot_model, software,
                    (extract(epoch FROM last_seen) * 1000000)::BIGINT FROM cells ORDER BY name",
            &[],
        )
        .await
        .map_err(err)?
        .into_iter()
        .map(|r| PlantCell {
            name: r.get(0),
            robot_model: r.get(1),
            software: r.get(2),
            last_seen_us: r.get(3),
        })
        .collect();
    let tools = tx
        .query(
            "SELECT cell, n, name, tip, tolerance_mm, notes FROM tools ORDER BY cell, n",
            &[],
        )
        .await
        .map_err(err)?
        .into_iter()
        .filter_map(|r| {
            let n: i16 = r.get(1);
            Some(PlantTool {
                cell: r.get(0),
                tool: ToolInfo {
                    n: u8::try_from(n).ok()?,
                    name: r.get(2),
                    tip: r.get(3),
                    tolerance_mm: r.get(4),
                    notes: r.get(5),
                },
            })
        })
        .collect();
    let mut records = Vec::new();
    for r in tx
        .query(
            "SELECT cell, uid, record FROM records ORDER BY t_us, cell, local_id",
            &[],
        )
        .await
        .map_err(err)?
    {
        let json: serde_json::Value = r.get(2);
        // A record this version cannot read (a newer bridge's) is left out, not misread.
        if let Ok(record) = serde_json::from_value::<ToolRecord>(json) {
            records.push(PlantRecord {
                cell: r.get(0),
                uid: r.get(1),
                record,
            });
        }
    }
    tx.commit().await.map_err(err)?;
    Ok(PlantSnapshot {
        cells,
        tools,
        records,
    })
}
