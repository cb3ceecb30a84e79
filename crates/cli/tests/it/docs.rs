//! The docs say what the stores say: every generated table (`just docs`) and every SQL
//! example's output is checked against the committed store it comes from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use funnel::report;
use sqlx::{Column, Row, TypeInfo, ValueRef};

fn root() -> PathBuf {
    funnel_core::paths::checkout()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn generated_tables_match_their_stores() {
    let root = root();
    let paper = report::Papers::load(&root.join("configs")).expect("paper numbers");
    let rt = runtime();
    let docs = report::generated_docs(&root).expect("docs");
    assert!(
        docs.iter().any(|d| d.ends_with("docs/results.md")),
        "{docs:?}"
    );
    for doc in docs {
        let text = std::fs::read_to_string(&doc).expect("doc");
        let mut tables = BTreeMap::new();
        for marker in report::doc_studies(&text) {
            let (study, mixed) = report::study_marker(&marker);
            let t = rt
                .block_on(report::study_report(&root.join(study), &paper, true, mixed))
                .unwrap_or_else(|e| {
                    panic!(
                        "{}: {study}: {}",
                        doc.display(),
                        funnel_core::error_chain(&e)
                    )
                });
            tables.insert(marker, t);
        }
        let fresh = report::update_results_doc(&doc, &text, &tables).expect("blocks");
        assert!(
            fresh == text,
            "{} differs from its stores: run `just docs`",
            doc.display()
        );
    }
}

#[test]
fn a_block_is_replaced_and_an_unclosed_one_is_refused() {
    let doc = "intro\n<!-- study: results/x -->\nold\n<!-- end study -->\nafter\n";
    let tables = BTreeMap::from([("results/x".to_string(), "new\n".to_string())]);
    let out = report::update_results_doc(Path::new("d.md"), doc, &tables).expect("update");
    assert_eq!(
        out,
        "intro\n<!-- study: results/x -->\nnew\n<!-- end study -->\nafter\n"
    );
    assert_eq!(report::doc_studies(doc), ["results/x"]);
    let e = report::update_results_doc(Path::new("d.md"), "<!-- study: results/x -->\n", &tables)
        .expect_err("unclosed");
    assert!(e.to_string().contains("line 1"), "{e}");
}

/// A cell as `sqlite3 -column` prints it: reals in their shortest form with a decimal point.
fn cell(row: &sqlx::sqlite::SqliteRow, i: usize) -> String {
    let raw = row.try_get_raw(i).expect("value");
    if raw.is_null() {
        return String::new();
    }
    match raw.type_info().name() {
        "INTEGER" => row.get::<i64, _>(i).to_string(),
        "REAL" => format!("{:?}", row.get::<f64, _>(i)),
        _ => row.get::<String, _>(i),
    }
}

/// Every ```sql block of docs/sweeps.md, followed by the ```text block of its output, gives
/// that output on the committed store it names (results/table1-point/store.db).
#[test]
fn sweeps_doc_sql_examples_print_what_the_doc_shows() {
    let root = root();
    let doc = std::fs::read_to_string(root.join("docs/sweeps.md")).expect("docs/sweeps.md");
    let rt = runtime();
    let pool = rt
        .block_on(report::open_read_only(
            &root.join("results/table1-point/store.db"),
        ))
        .expect("store");
    let mut checked = 0;
    let mut rest = doc.as_str();
    while let Some(i) = rest.find("```sql\n") {
        rest = &rest[i + 7..];
        let end = rest.find("```").expect("closed sql block");
        let sql = &rest[..end];
        rest = &rest[end + 3..];
        let shown = rest
            .trim_start()
            .strip_prefix("```text\n")
            .and_then(|t| t.split("```").next())
            .expect("each SQL example is followed by its output");
        let mut lines = shown.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<&str> = lines.next().expect("header").split_whitespace().collect();
        let body: Vec<Vec<&str>> = lines
            .filter(|l| !l.trim_start().starts_with('-'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        let rows = rt
            .block_on(sqlx::query(sql).fetch_all(&pool))
            .unwrap_or_else(|e| panic!("query failed: {e}\n{sql}"));
        assert!(!rows.is_empty(), "no rows:\n{sql}");
        let cols: Vec<&str> = rows[0].columns().iter().map(|c| c.name()).collect();
        assert_eq!(cols, header, "{sql}");
        let got: Vec<Vec<String>> = rows
            .iter()
            .map(|r| (0..cols.len()).map(|i| cell(r, i)).collect())
            .collect();
        let want: Vec<Vec<String>> = body
            .iter()
            .map(|r| r.iter().map(|c| c.to_string()).collect())
            .collect();
        assert_eq!(got, want, "docs/sweeps.md shows other rows for:\n{sql}");
        checked += 1;
    }
    assert!(checked >= 3, "docs/sweeps.md shows {checked} SQL examples");
}
