//! The planar survey grid: cells, their centres in the site frame, and 8-neighbourhoods.

/// A cell by row (north to south) and column (west to east).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Cell {
    pub row: usize,
    pub col: usize,
}

/// A `rows × cols` grid of square cells of side `cell_m` metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub rows: usize,
    pub cols: usize,
    pub cell_m: f64,
}

impl Grid {
    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }
    pub fn index(&self, cell: Cell) -> usize {
        cell.row * self.cols + cell.col
    }
    pub fn cell(&self, index: usize) -> Cell {
        Cell {
            row: index / self.cols,
            col: index % self.cols,
        }
    }
    /// Centre of a cell in metres (x east, y south).
    pub fn centre(&self, cell: Cell) -> (f64, f64) {
        (
            (cell.col as f64 + 0.5) * self.cell_m,
            (cell.row as f64 + 0.5) * self.cell_m,
        )
    }
    /// The cell at `(row + dr, col + dc)`, if it lies inside the grid.
    pub fn offset(&self, cell: Cell, dr: isize, dc: isize) -> Option<Cell> {
        let row = cell.row.checked_add_signed(dr)?;
        let col = cell.col.checked_add_signed(dc)?;
        (row < self.rows && col < self.cols).then_some(Cell { row, col })
    }
    /// The in-grid 8-neighbours in a fixed order (row-major over the 3×3 block), each with
    /// its sub-block `(dr + 1, dc + 1)` of the observing image.
    pub fn neighbours(&self, cell: Cell) -> impl Iterator<Item = (Cell, usize, usize)> + '_ {
        (-1isize..=1)
            .flat_map(|dr| (-1isize..=1).map(move |dc| (dr, dc)))
            .filter(|&(dr, dc)| (dr, dc) != (0, 0))
            .filter_map(move |(dr, dc)| {
                self.offset(cell, dr, dc)
                    .map(|n| (n, (dr + 1) as usize, (dc + 1) as usize))
            })
    }
}
