// The production workflow end to end on the digital twin (issue 15, "Done when"):
// calibrate, write the TCP into tool 1 (old and new shown, confirmed, read back equal),
// check it (passes), bend the twin's tool by 0.3 mm through the test hook, check again
// (fails with a deviation near 0.3 mm), accept the correction (written the same way),
// check once more (passes); the history shows all of it and the drift plot draws; an
// observer sees the history and cannot write.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { readFileSync, rmSync, writeFileSync } from 'node:fs';
import { startBridge, launchBrowser, watchErrors, OUT_DIR, getJson, waitForResult, TOOL_DATA_LINE, TWIN_FAST } from './lib.mjs';

const CALIBRATION_TIMEOUT_MS = 8 * 60 * 1000;
const CHECK_TIMEOUT_MS = 3 * 60 * 1000;
// The bend: 0.3 mm in the flange frame.
const BEND = [0.2, -0.2, 0.1];

/** Number of distinct colours in a canvas (a blank canvas has one or two). */
async function canvasColours(page, id) {
  return page.evaluate((id) => {
    const c = document.getElementById(id);
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return seen.size;
  }, id);
}

/** The write dialog's rows as { name: [old, new, diff] }. */
async function writeRows(page) {
  return page.evaluate(() => Object.fromEntries([...document.querySelectorAll('#write-rows tr')].map((tr) => {
    const cells = [...tr.children].map((c) => c.textContent);
    return [cells[0], cells.slice(1).map(Number)];
  })));
}

/** Writes through the dialog: waits for old/new, confirms, waits for the read back. */
async function writeConfirmed(page, what) {
  await page.locator('#btn-write-confirm:not([disabled])').waitFor({ timeout: 30000 });
  const rows = await writeRows(page);
  assert.equal(Object.keys(rows).length, 6, `${what}: X, Y, Z, A, B, C side by side`);
  for (const [name, [o, n, d]] of Object.entries(rows)) {
    assert.ok([o, n, d].every(Number.isFinite), `${what}: ${name} ${o} ${n} ${d}`);
    if (name.endsWith('[mm]')) assert.ok(Math.abs(n - o - d) < 2e-3, `${what}: ${name} difference`);
  }
  console.log(`# ${what}: ${JSON.stringify(rows)}`);
  await page.click('#btn-write-confirm');
  await page.locator('#write-outcome.ok', { hasText: 'read back equal' }).waitFor({ timeout: 30000 });
  return rows;
}

/** Runs a check of the result panel's tool; returns the verdict's text. */
async function check(page) {
  await page.locator('#btn-check:not([disabled])').waitFor({ timeout: 30000 });
  await page.click('#btn-check');
  const started = Date.now();
  try {
    await page.locator('#check-result', { hasText: /PASSED|FAILED/ }).waitFor({ timeout: CHECK_TIMEOUT_MS });
  } catch (e) {
    // What the page said, for the failure to be read.
    await page.screenshot({ path: path.join(OUT_DIR, 'production-check-timeout.png'), fullPage: true });
    const said = await page.evaluate(() => ['run-status', 'check-result', 'error', 'log'].map((id) => `${id}: ${document.getElementById(id).textContent.slice(-3000)}`).join('\n'));
    throw new Error(`${e.message}\n${said}`);
  }
  const text = await page.locator('#check-result').textContent();
  console.log(`# check in ${((Date.now() - started) / 1000).toFixed(1)} s: ${text}`);
  return text;
}

function deviation(text) {
  const m = /deviation ([\d.]+) mm \(X ([-+\d.]+), Y ([-+\d.]+), Z ([-+\d.]+) mm, flange frame\), 95% bound ([\d.]+) mm/.exec(text);
  assert.ok(m, `no deviation in ${text}`);
  return { norm: Number(m[1]), d: [Number(m[2]), Number(m[3]), Number(m[4])], bound: Number(m[5]) };
}

test('calibrate, write to tool 1, check, bend 0.3 mm, check fails, correct, history and drift; observer read-only', { timeout: CALIBRATION_TIMEOUT_MS + 4 * CHECK_TIMEOUT_MS + 120000 }, async () => {
  const dataDir = path.join(OUT_DIR, 'data-production');
  const sessionDir = path.join(OUT_DIR, 'session-production');
  rmSync(dataDir, { recursive: true, force: true });
  rmSync(sessionDir, { recursive: true, force: true });
  const bridge = await startBridge([...TWIN_FAST, '--test-hooks', '--camera-fps', '5', '--data-dir', dataDir, '--session-dir', sessionDir]);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1600, height: 1300 } });
    const errors = watchErrors(op);
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    // The tool library: the operator names tool 1.
    await op.fill('#tool-edit-n', '1');
    await op.fill('#tool-edit-name', 'cone 30');
    await op.fill('#tool-edit-tip', 'cone');
    await op.fill('#tool-edit-tol', '0.1');
    await op.click('#btn-tool-save');
    await op.locator('#tools-rows tr', { hasText: 'cone 30' }).waitFor({ timeout: 10000 });

    // Calibrate at full speed.
    await op.fill('#speed', '100');
    await op.click('#btn-start');
    const started = Date.now();
    const { toolData, error } = await waitForResult(op, { timeoutMs: CALIBRATION_TIMEOUT_MS, failure: /failed/ });
    assert.match(toolData, TOOL_DATA_LINE, error);
    console.log(`# calibrated in ${Math.round((Date.now() - started) / 1000)} s: ${toolData}`);

    // The observer joins now (two pages rendering the twin's frames during the calibration
    // load a shared machine more than the twin's real-time controller tolerates): it sees the
    // library and cannot save.
    const obs = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
    await obs.goto(bridge.url);
    await obs.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await obs.locator('#tools-rows tr', { hasText: 'cone 30' }).waitFor({ timeout: 10000 });
    assert.ok(await obs.locator('#btn-tool-save').isDisabled(), 'observer cannot save a tool');

    // Write to tool 1: the slot is read, old and new shown with the difference, confirmed.
    await op.fill('#tool-number', '1');
    await op.locator('#btn-write', { hasText: 'Write to tool 1' }).waitFor();
    await op.click('#btn-write');
    const first = await writeConfirmed(op, 'write of the calibration into tool 1');
    const truth0 = (await getJson(`${bridge.url}test/ground-truth`)).tcp_flange_mm;
    assert.ok(Math.abs(first['X [mm]'][1] - truth0[0]) < 0.05, 'the new X is the calibrated one');
    await op.locator('section.result').screenshot({ path: path.join(OUT_DIR, 'production-write.png') });
    // The observer saw what was written, and has no working write or check.
    await obs.locator('#write-outcome', { hasText: 'read back equal' }).waitFor({ timeout: 10000 });
    for (const id of ['#btn-write', '#btn-check', '#btn-tool-save']) {
      assert.ok(await obs.locator(id).isDisabled(), `observer's ${id} is disabled`);
    }

    // Check it: the unchanged tool passes.
    const pass1 = await check(op);
    assert.match(pass1, /PASSED/);
    const d1 = deviation(pass1);
    assert.ok(d1.norm < 0.1, `unchanged tool deviation ${d1.norm} mm`);

    // Bend the twin's tool by 0.3 mm: the check fails with that deviation.
    const bent = await getJson(`${bridge.url}test/bend-tool?dx=${BEND[0]}&dy=${BEND[1]}&dz=${BEND[2]}`);
    assert.ok(!bent.error, JSON.stringify(bent));
    // No pause after the bend: a frame from before it must not count as the check's first view.
    const fail = await check(op);
    assert.match(fail, /FAILED/);
    const d2 = deviation(fail);
    const shift = Math.hypot(...BEND);
    // The real deviation: the bent tool's true TCP minus the value in tool 1.
    const stored = ['X [mm]', 'Y [mm]', 'Z [mm]'].map((k) => first[k][1]);
    const real = bent.tcp_flange_mm.map((v, i) => v - stored[i]);
    const err = Math.hypot(...d2.d.map((v, i) => v - real[i]));
    console.log(`# bent by ${shift.toFixed(3)} mm: deviation ${d2.norm} mm (${d2.d}), 95% bound ${d2.bound} mm; real deviation ${Math.hypot(...real).toFixed(4)} mm (${real.map((v) => v.toFixed(4))}); off by ${err.toFixed(4)} mm`);
    assert.ok(Math.abs(d2.norm - shift) < 0.05, `deviation ${d2.norm} mm for a bend of ${shift} mm`);
    // The goal: within 0.03 mm of the real deviation.
    assert.ok(err < 0.03, `deviation off the real one by ${err} mm`);
    assert.ok(err <= d2.bound, `the real deviation is inside the reported 95 % bound`);
    await op.locator('section.result').screenshot({ path: path.join(OUT_DIR, 'production-check-failed.png') });

    // Accept the correction: the same write-and-confirm path.
    await op.locator('#btn-correct:not([disabled])').waitFor({ timeout: 10000 });
    await op.click('#btn-correct');
    const corr = await writeConfirmed(op, 'write of the corrected TCP into tool 1');
    assert.ok(Math.abs(corr['X [mm]'][2] - d2.d[0]) < 2e-3, 'the correction moves X by the deviation');
    // And the corrected tool passes.
    const pass2 = await check(op);
    assert.match(pass2, /PASSED/);

    // The history: calibration, writes, checks; the drift plot draws.
    await op.fill('#hist-n', '1');
    await op.dispatchEvent('#hist-n', 'input');
    const kinds = async (page) => page.evaluate(() => [...document.querySelectorAll('#history-rows tr')].map((tr) => `${tr.children[1].textContent}:${tr.children[11].textContent}`));
    await op.waitForFunction(() => document.querySelectorAll('#history-rows tr').length >= 6, null, { timeout: 10000 });
    const hist = await kinds(op);
    console.log(`# history of tool 1: ${hist.join(', ')}`);
    assert.deepEqual(hist, ['calibration:calibrated', 'write:written', 'check:passed', 'check:failed', 'write:written', 'check:passed']);
    assert.ok(await canvasColours(op, 'drift-canvas') > 6, 'the drift plot draws');
    await op.locator('#drift-canvas').scrollIntoViewIfNeeded();
    await op.locator('section.tools-panel').screenshot({ path: path.join(OUT_DIR, 'production-tools.png') });
    await op.locator('#drift-canvas').screenshot({ path: path.join(OUT_DIR, 'production-drift.png') });
    await op.screenshot({ path: path.join(OUT_DIR, 'production-full.png'), fullPage: true });
    // CSV export of the history.
    const [download] = await Promise.all([op.waitForEvent('download'), op.click('#btn-csv')]);
    const csvPath = path.join(OUT_DIR, 'production-history.csv');
    await download.saveAs(csvPath);
    const csv = readFileSync(csvPath, 'utf8').trim().split('\n');
    assert.equal(csv.length, 1 + hist.length, 'the CSV has a header and every history row');
    assert.match(csv[0], /^time_utc,kind,tool,x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,bound95_mm/);

    // The observer sees the same history and still cannot write.
    await obs.fill('#hist-n', '1');
    await obs.dispatchEvent('#hist-n', 'input');
    await obs.waitForFunction(() => document.querySelectorAll('#history-rows tr').length >= 6, null, { timeout: 10000 });
    assert.deepEqual(await kinds(obs), hist);
    for (const id of ['#btn-write', '#btn-check', '#btn-correct', '#btn-tool-save']) {
      assert.ok(await obs.locator(id).isDisabled(), `observer's ${id} is disabled`);
    }
    await obs.locator('section.tools-panel').screenshot({ path: path.join(OUT_DIR, 'production-tools-observer.png') });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
    writeFileSync(path.join(OUT_DIR, 'bridge-production.log'), bridge.log());
  }
});
