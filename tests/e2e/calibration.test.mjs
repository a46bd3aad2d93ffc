// The operator's app end to end on the digital twin: a calibration started with
// one button completes within 0.05 mm of the twin's ground truth; an observer sees
// the same progress and result read-only; a move that violates a limit is shown
// and never sent; a killed bridge shows "bridge lost" and the page reconnects.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { rmSync, writeFileSync } from 'node:fs';
import {
  startBridge, launchBrowser, watchErrors, OUT_DIR, getJson, parseToolData, waitForResult, TOOL_DATA_LINE, TWIN_FAST,
} from './lib.mjs';

const CALIBRATION_TIMEOUT_MS = 8 * 60 * 1000;

/** Number of distinct colours in a canvas (a blank canvas has one or two). */
async function canvasColours(page, id) {
  return page.evaluate((id) => {
    const c = document.getElementById(id);
    const tmp = document.createElement('canvas');
    tmp.width = c.width; tmp.height = c.height;
    const ctx = tmp.getContext('2d');
    ctx.drawImage(c, 0, 0);
    const d = ctx.getImageData(0, 0, tmp.width, tmp.height).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return seen.size;
  }, id);
}

test('one-button calibration on the twin: result within 0.05 mm, observer sees it read-only', { timeout: CALIBRATION_TIMEOUT_MS + 60000 }, async () => {
  // 5 fps: the twin renders 2048 x 2048 frames, and this machine shares two cores
  // between the bridge, the operator's page and the observer's page.
  // The session log (every command, reply, state and result) stays in OUT_DIR.
  const sessionDir = path.join(OUT_DIR, 'session-calibration');
  rmSync(sessionDir, { recursive: true, force: true });
  const bridge = await startBridge([...TWIN_FAST, '--test-hooks', '--camera-fps', '5', '--session-dir', sessionDir]);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1600, height: 1300 } });
    const errors = watchErrors(op);
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    const obs = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
    await obs.goto(bridge.url);
    await obs.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await obs.locator('#banner', { hasText: 'read-only' }).waitFor({ timeout: 5000 });
    assert.ok(await obs.locator('#btn-start').isDisabled(), 'observer has no working Start');
    assert.ok(await obs.locator('#btn-stop').isEnabled(), 'anyone may press STOP, an observer too');

    // The live view shows the tool with the detection drawn on it.
    await op.waitForFunction(() => /tip u [\d.]+ v/.test(document.getElementById('live-stats').textContent + '') ||
      document.getElementById('live-stats').textContent.includes('fps'), null, { timeout: 30000 });
    await op.click('details.toggles-fold summary');
    for (const id of ['ov-mask']) await op.check(`#${id}`);
    await op.waitForTimeout(500);
    await op.locator('section.live').screenshot({ path: path.join(OUT_DIR, 'live-view.png') });
    assert.ok(await canvasColours(op, 'live-canvas') > 20, 'live view is not blank');
    await op.uncheck('#ov-mask');

    // Full speed: the twin's moves are simulated in real time.
    await op.fill('#speed', '100');
    // What the page says while it runs (issue 29: the bound shrinking towards the target),
    // recorded in the page itself every 100 ms from the press of Start.
    await op.evaluate(() => {
      window.__bounds = [];
      window.__said = [];
      const t0 = performance.now();
      const seen = () => {
        const said = `${document.getElementById('run-status').textContent} | ${document.getElementById('progress-text').textContent}`;
        const prev = window.__said[window.__said.length - 1];
        if (!prev || prev.said !== said) window.__said.push({ t: ((performance.now() - t0) / 1000).toFixed(1), said });
        const m = /95 % bound ([\d.]+) mm, target ([\d.]+) mm/.exec(document.getElementById('progress-text').textContent);
        const last = window.__bounds[window.__bounds.length - 1];
        if (m && (!last || last.bound !== Number(m[1]))) window.__bounds.push({ bound: Number(m[1]), target: Number(m[2]) });
      };
      window.__boundTimer = setInterval(seen, 100);
    });
    const movesBefore = (await getJson(`${bridge.url}test/move-log`)).moves.length;
    const started = Date.now();
    await op.click('#btn-start');
    // Mid-run: the preview animates a planned move; the observer sees progress.
    await op.locator('#move-check.ok').waitFor({ timeout: 60000 });
    await op.locator('section.preview').screenshot({ path: path.join(OUT_DIR, 'preview-mid-move.png') });
    assert.ok(await canvasColours(op, 'preview-canvas') > 20, '3D preview is not blank');
    await obs.waitForFunction(() => /move [1-9]/.test(document.getElementById('run-status').textContent), null, { timeout: 60000 });

    // Mid-run: the bound is shown against its target.
    await op.locator('#progress-text', { hasText: /95 % bound [\d.]+ mm, target/ }).waitFor({ timeout: CALIBRATION_TIMEOUT_MS });
    await op.locator('section.run').screenshot({ path: path.join(OUT_DIR, 'calibration-bound.png') }).catch(() =>
      op.screenshot({ path: path.join(OUT_DIR, 'calibration-bound.png') }));

    // Wait for the result or a failure, reporting progress meanwhile.
    const { toolData: line, error } = await waitForResult(op, { timeoutMs: CALIBRATION_TIMEOUT_MS, progressMs: 15000 });
    assert.match(line, TOOL_DATA_LINE, error);
    const seconds = (Date.now() - started) / 1000;
    const bounds = await op.evaluate(() => { clearInterval(window.__boundTimer); return window.__bounds; });
    if (process.env.TCPCAL_E2E_TIMELINE) console.log((await op.evaluate(() => window.__said)).map((x) => `# ${x.t} s ${x.said}`).join('\n'));
    // The calibration's moves: the twin's log from Start to the result (the way back to the
    // start pose included).
    const moves = (await getJson(`${bridge.url}test/move-log`)).moves.length - movesBefore;
    console.log(`# Start to result in ${seconds.toFixed(1)} s, ${moves} moves; bound shown ${bounds.map((b) => b.bound.toFixed(3)).join(' -> ')} mm (target ${bounds[0]?.target} mm)`);
    assert.ok(moves <= 24, `${moves} moves`);
    // The bound went down towards the target, ending at it.
    assert.ok(bounds.length >= 2, JSON.stringify(bounds));
    const last = bounds[bounds.length - 1];
    assert.ok(last.bound < bounds[0].bound, JSON.stringify(bounds));
    assert.ok(last.bound <= last.target, JSON.stringify(bounds));
    const tool = parseToolData(line);
    const truth = await getJson(`${bridge.url}test/ground-truth`);
    const [gx, gy, gz] = truth.tcp_flange_mm;
    const dist = Math.hypot(tool.X - gx, tool.Y - gy, tool.Z - gz);
    console.log(`# calibrated ${line}; ground truth ${gx}, ${gy}, ${gz}; distance ${dist.toFixed(4)} mm`);
    assert.ok(dist <= 0.05, `TCP ${dist} mm from the ground truth`);
    await op.locator('section.result').screenshot({ path: path.join(OUT_DIR, 'result-panel.png') });
    await op.screenshot({ path: path.join(OUT_DIR, 'operator-full.png'), fullPage: true });

    // The observer got the same result.
    await obs.locator('#tool-data', { hasText: /^\$TOOL_DATA\[\d+\]=\{X / }).waitFor({ timeout: 20000 });
    assert.equal((await obs.locator('#tool-data').textContent()).trim(), line.trim());
    await obs.screenshot({ path: path.join(OUT_DIR, 'observer-full.png'), fullPage: true });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
    // The bridge's log (every move_started / move_result) stays for a failed run to be read.
    writeFileSync(path.join(OUT_DIR, 'bridge-calibration.log'), bridge.log());
  }
});

test('a planned move that violates a limit is drawn red and never sent', async () => {
  const bridge = await startBridge(['--test-hooks']);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1600, height: 1100 } });
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    const before = (await getJson(`${bridge.url}test/move-log`)).moves.length;
    // Turning A6 by a full turn moves the TCP little but passes A6's +-350 deg limit.
    await op.waitForFunction(() => document.getElementById('man-a6').value !== '0', null, { timeout: 10000 });
    const a6 = Number(await op.inputValue('#man-a6'));
    await op.fill('#man-a6', String(a6 >= 0 ? a6 - 375 : a6 + 375));
    await op.click('#btn-manual');
    await op.locator('#move-check.refused').waitFor({ timeout: 10000 });
    assert.match(await op.locator('#move-check').textContent(), /A6/);
    await op.waitForTimeout(300);
    await op.locator('section.preview').screenshot({ path: path.join(OUT_DIR, 'preview-refused.png') });
    await op.waitForTimeout(1000);
    const log = (await getJson(`${bridge.url}test/move-log`)).moves;
    assert.equal(log.length, before, 'no move reached the controller');
    assert.ok(!log.some((m) => Math.abs(m.to_deg[5]) > 350), 'no move beyond the A6 limit');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('killing the bridge mid-run shows "bridge lost" and the page reconnects when it is back', async () => {
  let bridge = await startBridge(['--test-hooks', '--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await op.click('#btn-start');
    await op.waitForFunction(() => /move [2-9]/.test(document.getElementById('run-status').textContent), null, { timeout: 60000 });
    const listen = new URL(bridge.url).host;
    bridge.proc.kill('SIGKILL');
    await op.locator('#status', { hasText: 'bridge lost' }).waitFor({ timeout: 10000 });
    await op.locator('#error', { hasText: 'Bridge lost' }).waitFor({ timeout: 5000 });
    await op.screenshot({ path: path.join(OUT_DIR, 'bridge-lost.png') });
    bridge = await startBridge(['--test-hooks', '--camera-fps', '5'], listen);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    assert.ok(await op.locator('#error').isHidden(), 'the error clears after reconnecting');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
