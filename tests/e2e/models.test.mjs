// Issue 16's robot models in the page: a bridge started with --robot-model drives that arm's
// twin, the page names the arm over its 3D preview and draws it, and a calibration on it
// ends within 0.05 mm of the twin's ground truth.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import {
  startBridge, launchBrowser, watchErrors, OUT_DIR, getJson, parseToolData, waitForResult, TOOL_DATA_LINE, TWIN_FAST,
} from './lib.mjs';

const CALIBRATION_TIMEOUT_MS = 8 * 60 * 1000;

test('the KR 6 R700 sixx: named over the preview, drawn, and calibrated within 0.05 mm', { timeout: CALIBRATION_TIMEOUT_MS + 60000 }, async () => {
  const bridge = await startBridge([...TWIN_FAST, '--test-hooks', '--camera-fps', '5', '--robot-model', 'kr6_r700_sixx']);
  const browser = await launchBrowser();
  try {
    const op = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
    const errors = watchErrors(op);
    await op.goto(`${bridge.url}#token=${bridge.token}`);
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await op.locator('#preview-arm', { hasText: 'KR 6 R700 sixx' }).waitFor({ timeout: 10000 });
    await op.waitForTimeout(500);
    await op.screenshot({ path: path.join(OUT_DIR, 'preview-kr6-r700-named.png') });
    await op.fill('#speed', '100');
    await op.click('#btn-start');
    // A move the page checked with the KR 6's kinematics and the bridge accepted.
    await op.locator('#move-check.ok').waitFor({ timeout: 60000 });
    await op.locator('section.preview').screenshot({ path: path.join(OUT_DIR, 'preview-kr6-r700.png') });
    const { toolData: line, error } = await waitForResult(op, { timeoutMs: CALIBRATION_TIMEOUT_MS });
    assert.match(line, TOOL_DATA_LINE, error);
    const tool = parseToolData(line);
    const truth = await getJson(`${bridge.url}test/ground-truth`);
    const [gx, gy, gz] = truth.tcp_flange_mm;
    const dist = Math.hypot(tool.X - gx, tool.Y - gy, tool.Z - gz);
    console.log(`# KR 6 R700 sixx: ${line}; ground truth ${gx}, ${gy}, ${gz}; distance ${dist.toFixed(4)} mm`);
    assert.ok(dist <= 0.05, `TCP ${dist} mm from the ground truth`);
    const moves = (await getJson(`${bridge.url}test/move-log`)).moves;
    assert.ok(moves.length > 10, `${moves.length} moves`);
    await op.screenshot({ path: path.join(OUT_DIR, 'operator-kr6-r700.png') });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('without --robot-model the page names the KR 10 R1100 sixx', async () => {
  const bridge = await startBridge();
  const browser = await launchBrowser();
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await page.goto(`${bridge.url}#token=${bridge.token}`);
    await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await page.locator('#preview-arm', { hasText: 'KR 10 R1100 sixx' }).waitFor({ timeout: 10000 });
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
