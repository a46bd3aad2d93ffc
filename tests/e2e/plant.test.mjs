// The plant page (issue 30): two cells' histories replicated by their bridges into a
// PostgreSQL of the test's own, shown by `tcpcal plant`: both cells with their state, their
// tools, a failed check marked, a drifting tool with its trend and the date it leaves its
// tolerance, filters and the CSV export; the page says so when the database is gone.
// The cells' older history (weeks of checks) is written into their SQLite files before
// their bridges start, as a bridge of an earlier version would have left it.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync, spawn } from 'node:child_process';
import { chmodSync, existsSync, mkdirSync, readFileSync, readdirSync, rmSync, writeFileSync } from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { startBridge, launchBrowser, watchErrors, OUT_DIR } from './lib.mjs';

const DAY_MS = 86400e3;
const isRoot = process.getuid && process.getuid() === 0;

function pgBin(tool) {
  for (const dir of (process.env.PATH ?? '').split(':')) {
    if (existsSync(path.join(dir, tool))) return path.join(dir, tool);
  }
  const versions = readdirSync('/usr/lib/postgresql').sort();
  return path.join('/usr/lib/postgresql', versions[versions.length - 1], 'bin', tool);
}

/** Runs a PostgreSQL tool, as the postgres user when we are root (it refuses root). */
function pg(tool, args) {
  const [cmd, all] = isRoot ? ['runuser', ['-u', 'postgres', '--', pgBin(tool), ...args]] : [pgBin(tool), args];
  return execFileSync(cmd, all, { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'] });
}

async function freePort() {
  const s = net.createServer();
  await new Promise((r) => s.listen(0, '127.0.0.1', r));
  const { port } = s.address();
  await new Promise((r) => s.close(r));
  return port;
}

/** A PostgreSQL server in `dir` on 127.0.0.1:port with role tcpcal and database plant. */
async function startPostgres(dir) {
  mkdirSync(dir, { recursive: true });
  writeFileSync(path.join(dir, 'pw'), 'super-e2e-pw');
  if (isRoot) execFileSync('chown', ['-R', 'postgres:postgres', dir]);
  const data = path.join(dir, 'data');
  pg('initdb', ['-D', data, '-U', 'postgres', '--auth=scram-sha-256', `--pwfile=${path.join(dir, 'pw')}`, '-E', 'UTF8', '--no-sync']);
  const port = await freePort();
  const start = () => pg('pg_ctl', ['-D', data, '-w', '-t', '60', '-l', path.join(dir, 'server.log'),
    '-o', `-p ${port} -k ${dir} -c listen_addresses=127.0.0.1 -c fsync=off`, 'start']);
  start();
  const psql = (sql) => execFileSync('psql', ['-h', '127.0.0.1', '-p', String(port), '-U', 'postgres', '-d', 'postgres', '-v', 'ON_ERROR_STOP=1', '-c', sql],
    { env: { ...process.env, PGPASSWORD: 'super-e2e-pw' }, stdio: ['ignore', 'pipe', 'pipe'] });
  psql("CREATE ROLE tcpcal LOGIN PASSWORD 'e2e-plant-pw'");
  psql('CREATE DATABASE plant OWNER tcpcal');
  return {
    port,
    url: `postgres://tcpcal:e2e-plant-pw@127.0.0.1:${port}/plant`,
    stop: () => { try { pg('pg_ctl', ['-D', data, '-w', '-m', 'fast', 'stop']); } catch { /* already stopped */ } },
  };
}

const frame = (x, y, z) => ({ x, y, z, a: 0, b: 0.3, c: 0 });
const STORED = frame(0.41, -1.08, 160.05);

/** SQL of one check of tool `n`, `daysAgo` days before `now`, deviation `dev` mm. */
function checkRow(now, n, daysAgo, dev, tol) {
  const norm = Math.hypot(...dev);
  const detail = JSON.stringify({ stored: STORED, deviation_mm: dev, tolerance_mm: tol, residual_rms_px: 0.1, images: 8 });
  const t = Math.round((now - daysAgo * DAY_MS) * 1000);
  return `INSERT INTO records (t_us, kind, n, x, y, z, a, b, c, bound95_mm, residual_mm, moves, outcome, software, detail)
    VALUES (${t}, 'check', ${n}, ${STORED.x + dev[0]}, ${STORED.y + dev[1]}, ${STORED.z + dev[2]}, 0, 0.3, 0, 0.01, ${norm}, 7,
    '${norm <= tol ? 'passed' : 'failed'}', 'e2e', '${detail}');`;
}

function writeRow(now, n, daysAgo) {
  const t = Math.round((now - daysAgo * DAY_MS) * 1000);
  const detail = JSON.stringify({ read_back: STORED, message: 'ok', request_id: n });
  return `INSERT INTO records (t_us, kind, n, x, y, z, a, b, c, outcome, software, detail)
    VALUES (${t}, 'write', ${n}, ${STORED.x}, ${STORED.y}, ${STORED.z}, 0, 0.3, 0, 'written', 'e2e', '${detail}');`;
}

const toolRow = (n, name, tip, tol) => `INSERT INTO tools (n, name, tip, tolerance_mm, notes) VALUES (${n}, '${name}', '${tip}', ${tol}, '');`;

/** Z of the drifting torch: +0.02 mm a week from its write 28 days ago, a little noise. */
const DRIFT_PER_DAY = 0.02 / 7;
const driftZ = (daysAgo, i) => DRIFT_PER_DAY * (28 - daysAgo) + (i % 2 ? 0.002 : -0.002);

/** Weeks of history of two cells, written into their files before the bridges replicate them. */
function history(now) {
  const weld1 = [toolRow(1, 'torch A', 'wire 1.2', 0.1), toolRow(2, 'gripper pin', 'pin', 0.2), writeRow(now, 1, 28), writeRow(now, 2, 20)];
  for (let i = 0, d = 26; d >= 2; i++, d -= 2) weld1.push(checkRow(now, 1, d, [0.003 * (i % 3 - 1), -0.002 * (i % 2), driftZ(d, i)], 0.1));
  for (let i = 0, d = 18; d >= 1; i++, d -= 3) weld1.push(checkRow(now, 2, d, [0.01 * (i % 2 ? 1 : -1), 0.005, -0.01], 0.2));
  const weld2 = [toolRow(1, 'torch B', 'wire 1.0', 0.1), toolRow(3, 'probe', 'ball 6', 0.05), writeRow(now, 1, 10), writeRow(now, 3, 3)];
  weld2.push(checkRow(now, 1, 8, [0.01, 0.0, 0.02], 0.1), checkRow(now, 1, 5, [0.0, 0.01, 0.03], 0.1), checkRow(now, 1, 1, [0.05, -0.02, 0.14], 0.1));
  return { weld1, weld2 };
}

async function startPlant(urlFile, token) {
  const proc = spawn(process.env.TCPCAL_CLI, ['plant', '--db-file', urlFile, '--listen', '127.0.0.1:0'],
    { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, TCPCAL_PLANT_TOKEN: token } });
  let log = '';
  proc.stderr.on('data', (d) => { log += d; });
  const link = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`tcpcal plant did not start:\n${log}`)), 20000);
    proc.stdout.on('data', (d) => {
      log += d;
      const m = /plant page: (\S+)/.exec(log);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    });
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`tcpcal plant exited with ${code}:\n${log}`)); });
  });
  return { link, stop: () => proc.kill('SIGINT'), log: () => log };
}

test('the plant page shows two cells, a failed check and a drifting tool with the date it leaves tolerance', { timeout: 180000 }, async () => {
  const dir = path.join(os.tmpdir(), `tcpcal-e2e-plant-${process.pid}`);
  rmSync(dir, { recursive: true, force: true });
  const db = await startPostgres(path.join(dir, 'pg'));
  const urlFile = path.join(dir, 'plant-db.url');
  writeFileSync(urlFile, db.url);
  chmodSync(urlFile, 0o600);
  const now = Date.now();
  const rows = history(now);
  const cells = [];
  let plant;
  const browser = await launchBrowser();
  try {
    for (const [name, sql, model] of [['weld-1', rows.weld1, 'kr16_2'], ['weld-2', rows.weld2, 'kr10_r1100_sixx']]) {
      const data = path.join(dir, name);
      const base = ['--robot', 'sim', '--camera', 'none', '--data-dir', data, '--robot-model', model];
      // A first start makes the cell's file; its older history goes in; then it replicates.
      const first = await startBridge(base);
      await first.stop();
      execFileSync('sqlite3', [path.join(data, 'tcpcal.sqlite'), sql.join('\n')]);
      cells.push(await startBridge([...base, '--plant-db-file', urlFile, '--cell-name', name]));
    }
    const records = rows.weld1.length + rows.weld2.length - 4;
    plant = await startPlant(urlFile, 'e2e-plant-token');
    assert.ok(!plant.log().includes('e2e-plant-pw'), 'the password is never printed');

    const page = await browser.newPage({ viewport: { width: 1280, height: 1000 } });
    const errors = watchErrors(page);
    // The bridges send their backlog at start; reload until the page has all of it.
    for (let i = 0; ; i++) {
      await page.goto(plant.link);
      const status = page.locator('#status', { hasText: 'records' });
      await status.waitFor({ timeout: 20000 });
      if ((await status.textContent()).includes(`2 cells, 4 tools, ${records} records`)) break;
      assert.ok(i < 30, `all ${records} records reach the plant: ${await status.textContent()}`);
      await page.waitForTimeout(500);
    }

    // The cells: robot models, the last check with its verdict, tools due.
    const w1 = page.locator('#cells tr[data-cell="weld-1"]');
    const w2 = page.locator('#cells tr[data-cell="weld-2"]');
    assert.match(await w1.textContent(), /kr16_2/);
    assert.match(await w2.locator('.last-check').textContent(), /T1 torch B\s*failed/);
    assert.equal(await w2.locator('.last-check .badge.failed').count(), 1, 'the failed check is marked');
    const due2 = await w2.locator('.tools-due').textContent();
    assert.match(due2, /T1 torch B/);
    assert.match(due2, /T3 probe/);

    // The failed check in torch B's chart, and its card.
    const torchB = page.locator('article[data-tool="weld-2/1"]');
    assert.match(await torchB.locator('h3').textContent(), /last check FAILED/);
    assert.equal(await torchB.locator('svg .check.failed').count(), 1, 'one failed check drawn as such');
    const probe = page.locator('article[data-tool="weld-2/3"]');
    assert.match(await probe.locator('h3').textContent(), /written, not checked since/);

    // The drifting torch: its trend, the date it leaves 0.1 mm, the chart's band, limits and dates.
    const torchA = page.locator('article[data-tool="weld-1/1"]');
    const forecast = await torchA.locator('.forecast').textContent();
    const m = /Z drifts \+(0\.\d{3}) mm per week: outside the 0\.100 mm tolerance in about (\d+) days \((\d{4}-\d{2}-\d{2})\)/.exec(forecast);
    assert.ok(m, forecast);
    assert.ok(Math.abs(Number(m[1]) - 0.02) <= 0.002, `the slope is the 0.02 mm/week made: ${forecast}`);
    // Z reaches 0.02/7 * 28 = 0.08 mm today: 0.02 mm to go at 0.02 mm a week is about 7 days.
    const days = Number(m[2]);
    assert.ok(days >= 5 && days <= 9, forecast);
    const expected = new Date(now + days * DAY_MS).toISOString().slice(0, 10);
    const leaves = new Date(m[3]).getTime();
    assert.ok(Math.abs(leaves - new Date(expected).getTime()) <= DAY_MS, `${m[3]} vs ${expected}`);
    const chart = torchA.locator('svg.chart');
    assert.equal(await chart.locator('.tolerance-band').count(), 1);
    assert.equal(await chart.locator('.limit-ucl').count(), 1);
    assert.equal(await chart.locator('.limit-lcl').count(), 1);
    assert.equal(await chart.locator('.trend').count(), 1);
    assert.equal(await chart.locator('.leaves-marker').count(), 1);
    assert.match(await chart.locator('text', { hasText: 'leaves tolerance' }).textContent(), new RegExp(m[3]));
    const ticks = await chart.locator('.date-tick').allTextContents();
    assert.ok(ticks.length >= 5 && ticks.every((t) => /^\d{4}-\d{2}-\d{2}$/.test(t)), ticks.join(' '));
    assert.ok(await chart.locator('.rule-break').count() > 0, 'the steady rise breaks a control rule');
    assert.match(await torchA.locator('h3').textContent(), /out of control/);
    assert.equal(await torchA.locator('svg .check.passed').count(), 13);
    // The stable gripper pin has no drift.
    assert.match(await page.locator('article[data-tool="weld-1/2"] .forecast').textContent(), /no significant drift/);

    await page.screenshot({ path: path.join(OUT_DIR, 'plant.png'), fullPage: true });
    await torchA.screenshot({ path: path.join(OUT_DIR, 'plant-drift.png') });

    // Filters: one cell, then only what needs attention.
    await page.selectOption('#f-cell', 'weld-2');
    assert.deepEqual(await page.locator('article.tool').evaluateAll((a) => a.map((e) => e.dataset.tool)), ['weld-2/1', 'weld-2/3']);
    assert.equal(await page.locator('#cells tbody tr').count(), 1);
    await page.selectOption('#f-cell', '');
    await page.check('#f-attention');
    const attention = await page.locator('article.tool').evaluateAll((a) => a.map((e) => e.dataset.tool));
    assert.deepEqual(attention, ['weld-1/1', 'weld-2/1', 'weld-2/3']);
    await page.uncheck('#f-attention');

    // CSV export of what the filters show.
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#csv')]);
    const csv = readFileSync(await download.path(), 'utf8').trim().split('\n');
    assert.match(csv[0], /^cell,uid,time_utc,kind,outcome,tool,x,y,z/);
    assert.equal(csv.length - 1, records, 'one line per record');
    assert.ok(csv.some((l) => l.startsWith('"weld-2",') && l.includes(',check,failed,1,')), 'the failed check is exported');

    // The cell's own Tools view draws the same drift: dates, the band, the limits, the forecast.
    const cellPage = await browser.newPage({ viewport: { width: 1600, height: 1300 } });
    await cellPage.goto(`${cells[0].url}#token=${cells[0].token}`);
    await cellPage.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await cellPage.fill('#hist-n', '1');
    await cellPage.dispatchEvent('#hist-n', 'input');
    await cellPage.waitForFunction(() => document.querySelectorAll('#history-rows tr').length >= 14, null, { timeout: 10000 });
    await cellPage.locator('#drift-canvas').scrollIntoViewIfNeeded();
    await cellPage.locator('#drift-canvas').screenshot({ path: path.join(OUT_DIR, 'plant-cell-drift.png') });
    await cellPage.close();

    // The database goes away: the page says so.
    db.stop();
    await page.reload();
    await page.locator('#status.error', { hasText: 'unreachable' }).waitFor({ timeout: 20000 });
    assert.ok(!(await page.locator('#status').textContent()).includes('e2e-plant-pw'));
    await page.screenshot({ path: path.join(OUT_DIR, 'plant-db-down.png') });
    assert.deepEqual(errors.filter((e) => !/503|Failed to load resource/.test(e)), []);
  } finally {
    await browser.close();
    if (plant) plant.stop();
    for (const c of cells) await c.stop();
    db.stop();
    rmSync(dir, { recursive: true, force: true });
  }
});
