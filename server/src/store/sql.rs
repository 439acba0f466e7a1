//! SQL text that both engines read the same way.

use std::fmt::Write;

/// `VALUES ($1, …, $cols), ($cols+1, …), …`: `rows` tuples of `cols` numbered parameters, for
/// multi-row inserts (sqlx's `QueryBuilder` over the generic driver writes `?`, which
/// PostgreSQL does not read).
pub(super) fn values(rows: usize, cols: usize) -> String {
    let mut sql = String::with_capacity(8 + rows * cols * 5);
    sql.push_str("VALUES ");
    for r in 0..rows {
        if r > 0 {
            sql.push_str(", ");
        }
        sql.push('(');
        for c in 0..cols {
            if c > 0 {
                sql.push_str(", ");
            }
            let _ = write!(sql, "${}", r * cols + c + 1);
        }
        sql.push(')');
    }
    sql
}

#[cfg(test)]
mod tests {
    #[test]
    fn parameters_are_numbered_across_rows() {
        assert_eq!(super::values(2, 3), "VALUES ($1, $2, $3), ($4, $5, $6)");
        assert_eq!(super::values(1, 1), "VALUES ($1)");
    }
}
